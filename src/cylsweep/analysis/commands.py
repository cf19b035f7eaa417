"""The analysis commands: fitmap, worst, certify and report, as library calls.

Each reads a result file, writes into an output directory and returns a JSON-able summary;
`cylsweep.cli` only parses arguments and prints. The certificate and the worst-case search are
cached in the output directory (`cache.py`), so a report after `worst` does not search again,
and so are the worst case's dense responses; the FIT maps and the worst case's figure are
recorded there under the same kind of key (`fitmap_figures.json`, `worst_<channel>_figures.json`),
so a report after `fitmap` and `worst` embeds them without drawing them again.

Before it works, a command checks every file it will write: its own earlier outputs (a file
of the kind it writes under that name) are replaced, anything else only with `overwrite`. A
command that fails leaves no directory it created empty behind.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import matplotlib

from cylsweep.analysis import certificate, fitmap, gradientmap, mapdraw, responses, sobol
from cylsweep.analysis.evaluate import MATLAB_DEFAULTS, Evaluation, PointEvaluator, tighter
from cylsweep.analysis.worst import (
    channel_value,
    compare_searches,
    grid_worst,
    refine,
    refine_by_gradient,
)
from cylsweep.errors import AnalysisError
from cylsweep.model.params import EXPERIMENT_THETA, Theta, scales, to_star
from cylsweep.plumbing.figures import FORMATS, save
from cylsweep.plumbing.json_cache import cached, store, stored, write_json
from cylsweep.plumbing.outputs import default_output_dir, refuse_foreign, replacing, writing_into
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.store.layout import FIT_GRADIENT
from cylsweep.store.reader import CHANNEL_CHOICES, ResultFile, load

#: What marks a file as an earlier output of these commands (see `outputs.foreign_reason`).
CACHE_KEYS = ("key", "value")
FITMAP_SUMMARY_KEYS = ("file", "inputs", "all_inputs")
FITMAP_TEXT = ("FIT of the candidate against the reference model",)
WORST_REPORT_KEYS = ("grid_worst", "refined_worst")
#: The record of the FIT maps drawn: per map, the size and mtime of each file, under a key.
FIGURES_FILE = "fitmap_figures.json"


def _stamp(path: Path) -> list[int] | None:
    """[size, mtime in ns] of a file, None if there is none."""
    try:
        st = path.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns]


def _key(rf: ResultFile, **extra: Any) -> dict[str, Any]:
    # `created` tells two runs of one config apart: a fresh sweep never reuses old results.
    return {
        "config_hash": rf.config_hash,
        "created": str(rf.attrs.get("created", "")),
        "points_done": int(rf.done.sum()),
        **extra,
    }


class Session:
    """One result file under analysis, with a lazily built evaluator shared by the steps.

    The file is read and checked once, here; the evaluator that re-solves points (for the
    certificate and the worst-case search) is built on first use, so `fitmap` then `worst`
    in one session compile the kernels once. Results are cached in `out_dir` under a key
    of the file's config hash, creation time and points done, so a later step or session
    on the same file reuses them.

    **Arguments:**

    - `results`: the HDF5 result file of `cylsweep run` (`cylsweep.store.reader.load`).
    - `out_dir`: the directory to write into, created when a step writes; by default
      `results/<file stem>/`.
    - `overwrite`: let the steps replace files that are not their own earlier outputs.
    - `progress`: the meter (`cylsweep.progress.ProgressMeter`) told each stage and the points
      it re-solves (none by default).

    **Raises:** `AnalysisError` if the result file cannot be used (see `load`), or
    `out_dir` exists and is not a directory.
    """

    def __init__(
        self,
        results: str | Path,
        out_dir: str | Path | None = None,
        overwrite: bool = False,
        progress: ProgressMeter = NO_PROGRESS,
    ):
        self.progress = progress
        self.rf = load(results)
        self.out_dir = Path(out_dir) if out_dir is not None else default_output_dir(Path(results))
        if self.out_dir.exists() and not self.out_dir.is_dir():
            raise AnalysisError(f"-o {self.out_dir}: exists and is not a directory")
        self.overwrite = overwrite
        self._evaluator: PointEvaluator | None = None

    # --- the files each step writes ----------------------------------------------------

    def _figures(self, stem: Path) -> dict[Path, tuple[str, ...]]:
        return {stem.with_suffix(f".{ext}"): () for ext in FORMATS}

    def certify_targets(self) -> dict[Path, tuple[str, ...]]:
        """The files `certify` writes, each with the JSON keys that mark it as its own."""
        return {self.out_dir / "certificate.json": CACHE_KEYS}

    def fitmap_targets(
        self, maps: Sequence[tuple[int, str]] | None = None
    ) -> dict[Path, tuple[str, ...]]:
        """The files `fitmap` writes (the certificate's included) for `maps` ((input,
        channel) pairs, by default all), each with its markers: JSON keys, text a text file
        begins with, or none for a figure (checked by type). A map's files in every format
        are included: a file in a format not drawn is removed where it is out of date."""
        out = self.certify_targets()
        out[self.out_dir / "fitmap_summary.json"] = FITMAP_SUMMARY_KEYS
        out[self.out_dir / "fitmap_summary.txt"] = FITMAP_TEXT
        out[self.out_dir / FIGURES_FILE] = CACHE_KEYS
        for i, c in maps if maps is not None else fitmap.all_maps(self.rf):
            out |= self._figures(fitmap.figure_stem(self.out_dir, c, i))
        return out

    def worst_targets(self, channel: str) -> dict[Path, tuple[str, ...]]:
        """The files `worst` writes for `channel` (the certificate's included), each with
        the JSON keys that mark it as its own (none for a figure)."""
        out = self.certify_targets()
        out[self.out_dir / f"worst_{channel}.json"] = CACHE_KEYS
        out[self.out_dir / f"worst_{channel}_report.json"] = WORST_REPORT_KEYS
        out[self._dense_file(channel)] = CACHE_KEYS
        out[self._drawn_file(channel)] = CACHE_KEYS
        return out | self._figures(self.out_dir / f"worst_{channel}_responses")

    def _figure_file(self, channel: str, fmt: str) -> Path:
        """The response figure in format `fmt` (its stem where `fmt` is empty)."""
        stem = self.out_dir / f"worst_{channel}_responses"
        return stem.with_suffix(f".{fmt}") if fmt else stem

    def _dense_file(self, channel: str) -> Path:
        return self.out_dir / f"worst_{channel}_dense.json"

    def _drawn_file(self, channel: str) -> Path:
        return self.out_dir / f"worst_{channel}_figures.json"

    def refuse_foreign(self, targets: dict[Path, tuple[str, ...]], command: str) -> None:
        """Refuse, before any work, to replace a file that is not an output of `command`.

        **Arguments:**

        - `targets`: the files the step will write, with their markers (`*_targets`).
        - `command`: the step's name, for the message.

        **Raises:** `AnalysisError` if a target is a directory, or, unless the session's
        `overwrite`, an existing target is not an earlier output of `command`.
        """
        refuse_foreign(targets, self.overwrite, AnalysisError, command)

    def writing(self) -> AbstractContextManager[None]:
        """The context of a step's writes: a failure leaves no new empty directory.

        **Returns:** a context manager; an `OSError` inside it is raised as a one-line
        `AnalysisError`.
        """
        return writing_into(self.out_dir, AnalysisError)

    @property
    def evaluator(self) -> PointEvaluator:
        """The `PointEvaluator` of the file's job, built on first use and then shared."""
        if self._evaluator is None:
            self._evaluator = PointEvaluator(self.rf.job, progress=self.progress)
        return self._evaluator

    # --- certificate -------------------------------------------------------------------

    def certify(self, size: int = certificate.DEFAULT_SAMPLE, seed: int = 0) -> dict:
        """How far the solver could move the FIT: `cylsweep certify`.

        A sample of grid points is re-solved at 100x tighter tolerances and at
        MATLAB-default-like ones (`cylsweep.analysis.certificate`); the largest change of
        FIT at the tighter ones is the "numerical FIT uncertainty" every figure states.
        Written to (and reused from) `certificate.json` in `out_dir`.

        **Arguments:**

        - `size`: random finished grid points to re-solve, besides each input's worst.
        - `seed`: the seed of that random draw.

        **Returns:** the certificate, a JSON-ready dict (`uncertainty` in %, per
        tolerance the change statistics, the sample, a `verdict`).

        **Raises:** `AnalysisError` if `size` is negative, a target is foreign (see
        `refuse_foreign`), or a file cannot be written.
        """
        if size < 0:
            raise AnalysisError(f"--sample must be >= 0, got {size}")
        self.refuse_foreign(self.certify_targets(), "certify")
        with self.writing():
            value, reused = cached(
                self.out_dir / "certificate.json",
                _key(self.rf, size=size, seed=seed),
                lambda: certificate.certify(
                    self.rf, self.evaluator, size, seed, progress=self.progress
                ),
            )
        if reused:
            self.progress.stage("certificate: reused from certificate.json")
        return value

    # --- global sensitivity ------------------------------------------------------------

    def sobol_targets(self, channel: str) -> dict[Path, tuple[str, ...]]:
        """The file `sobol` writes for `channel`, with the JSON keys that mark it as its own."""
        return {self.out_dir / f"sobol_{channel}.json": CACHE_KEYS}

    def sobol(self, channel: str = "min", base: int = sobol.DEFAULT_BASE, seed: int = 0) -> dict:
        """Sobol indices of the FIT of `channel` over the box, per input: `cylsweep sobol`
        (`cylsweep.analysis.sobol`). Written to (and reused from) `sobol_<channel>.json` in
        `out_dir`.

        **Returns:** the indices, a JSON-ready dict (`sobol.fit_sensitivity`).

        **Raises:** `AnalysisError` for a bad channel or base, a foreign target, or a file
        that cannot be written.
        """
        if channel not in CHANNEL_CHOICES:
            raise AnalysisError(
                f"unknown channel {channel!r}; choose one of {', '.join(CHANNEL_CHOICES)}"
            )
        if base < 8 or base & (base - 1):
            raise AnalysisError(f"--base must be a power of two, at least 8; got {base}")
        self.refuse_foreign(self.sobol_targets(channel), "sobol")
        self.progress.stage(f"Sobol indices: {base * 5} solves per input")
        with self.writing():
            value, reused = cached(
                self.out_dir / f"sobol_{channel}.json",
                _key(self.rf, channel=channel, base=base, seed=seed),
                lambda: sobol.fit_sensitivity(self.rf, self.evaluator, channel, base, seed),
            )
        if reused:
            self.progress.stage(f"Sobol indices: reused from sobol_{channel}.json")
        return value

    # --- fitmap -----------------------------------------------------------------------

    def fitmap(
        self,
        sample: int = certificate.DEFAULT_SAMPLE,
        formats: Sequence[str] = ("png",),
        inputs: Sequence[int | str] | None = None,
        channels: Sequence[str] | None = None,
        reuse: bool = False,
        processes: int | None = None,
        gradients: bool = False,
    ) -> dict[str, Any]:
        """FIT maps and their summary: `cylsweep fitmap`.

        Certifies first (`certify`, seed 0), so every map carries the numerical uncertainty;
        then writes a map per input and per channel (and their minimum), and
        `fitmap_summary.json` and `.txt`, into `out_dir`. The maps drawn are recorded in
        `fitmap_figures.json`, under a key of the file (as the certificate's) and of the
        uncertainty, so that a later `reuse` does not draw them again.

        **Arguments:**

        - `sample`: the certificate's sample size (see `certify`).
        - `formats`: the figure formats, of "png" and "svg". A map drawn without a format
          loses its file in that format where the record does not show it up to date.
        - `inputs`, `channels`: draw only the maps of these inputs (indices) and channels
          (of `CHANNEL_CHOICES`); all where None. The summary is of the whole file.
        - `reuse`: keep the files of a map recorded as up to date in every format asked
          for, and draw only the others (the report's way).
        - `processes`: the most processes that draw (default: one per available core).
        - `gradients`: also draw, for each map, |∇FIT| and the dominant parameter
          (`gradientmap`; the file must hold derivatives, `sensitivities: true`); their
          files are listed under `gradient_figures`.

        **Returns:** the summary: per input and over all, per channel, the share of the
        points with a defined FIT that are above 90 %, min, median and max, and the points
        where it is undefined, counted by reason (`fitmap.summary`); the uncertainty
        statement; the figures of the maps asked for (drawn or reused).

        **Raises:** `AnalysisError` if a format, input or channel is unknown (one line
        naming the valid choices), a target is foreign (see `refuse_foreign`), `sample` is
        negative, or a file cannot be written.
        """
        formats = fitmap.check_formats(formats)
        maps = fitmap.select_maps(self.rf, inputs, channels)
        targets = self.fitmap_targets(maps)
        if gradients:
            if not self.rf.has(FIT_GRADIENT):
                raise AnalysisError(
                    f"{self.rf.path} holds no derivatives: --gradients needs a file of a job "
                    "with `sensitivities: true`"
                )
            for i, c in maps:
                for what in ("gradient", "dominant"):
                    targets |= self._figures(gradientmap.figure_stem(self.out_dir, what, c, i))
        self.refuse_foreign(targets, "fitmap")
        with self.writing():
            cert = self.certify(sample)
            stats = fitmap.summary(self.rf)
            stats["numerical_uncertainty"] = certificate.statement(cert)
            files = self._maps(maps, formats, stats["numerical_uncertainty"], reuse, processes)
            stats["figures"] = [str(p) for p in files]
            if gradients:
                self.progress.stage(f"fitmap: drawing the derivatives of {len(maps)} maps")
                drawn = gradientmap.write(self.rf, self.out_dir, maps, formats)
                stats["gradient_figures"] = [str(p) for p in drawn]
            write_json(self.out_dir / "fitmap_summary.json", stats)
            with replacing(self.out_dir / "fitmap_summary.txt") as tmp:
                tmp.write_text(
                    fitmap.format_summary(stats) + "\n" + stats["numerical_uncertainty"] + "\n",
                    encoding="utf-8",
                )
        return stats

    def _maps(
        self,
        maps: list[tuple[int, str]],
        formats: tuple[str, ...],
        uncertainty: str,
        reuse: bool,
        processes: int | None,
    ) -> list[Path]:
        """Draw (or, with `reuse`, keep where up to date) the maps; their files in `formats`."""
        record_path = self.out_dir / FIGURES_FILE
        key = _key(
            self.rf,
            uncertainty=uncertainty,
            look=mapdraw.LOOK,
            matplotlib=matplotlib.__version__,
        )
        record: dict[str, dict[str, list[int]]] = stored(record_path, key, None) or {}
        # a file is up to date where it is as recorded: same size, same modification time
        current = {
            name: {
                fmt for fmt, stamp in entry.items() if _stamp(self._map_file(name, fmt)) == stamp
            }
            for name, entry in record.items()
        }
        names = {m: fitmap.figure_name(m[1], m[0]) for m in maps}
        todo = [m for m in maps if not (reuse and set(formats) <= current.get(names[m], set()))]
        if len(todo) < len(maps):
            self.progress.stage(f"fitmap: {len(maps) - len(todo)} maps drawn before, reused")
        if todo:
            self.progress.stage(f"fitmap: drawing {len(todo)} maps")
        fitmap.write_maps(
            self.rf,
            self.out_dir,
            uncertainty,
            formats,
            todo,
            processes,
            progress=self.progress,
        )
        for m in todo:
            name = names[m]
            kept = current.get(name, set()) - set(formats)
            for fmt in set(FORMATS) - set(formats) - kept:
                self._map_file(name, fmt).unlink(missing_ok=True)  # out of date
            record[name] = {
                fmt: _stamp(self._map_file(name, fmt))
                for fmt in FORMATS
                if fmt in kept | set(formats)
            }
        store(record_path, key, record)
        return [self._map_file(names[m], fmt) for m in maps for fmt in formats]

    def _map_file(self, name: str, fmt: str) -> Path:
        return (self.out_dir / name).with_suffix(f".{fmt}")

    # --- worst ------------------------------------------------------------------------

    def worst(
        self,
        channel: str = "min",
        theta: Theta | None = None,
        sample: int = certificate.DEFAULT_SAMPLE,
        max_iterations: int = 40,
        formats: Sequence[str] = ("png",),
        reuse: bool = False,
        gradient: bool = True,
    ) -> dict[str, Any]:
        """The lowest FIT of the file, refined off the grid: `cylsweep worst`.

        For each input, a direct search starts from its lowest grid points and re-solves
        off-grid points, and (`gradient`) L-BFGS-B with forward-mode gradients starts from
        the same points (`worst.refine_by_gradient`); both are reported, with the solves
        each needed and whether they agree (`gradient_worst`, `comparison`). The compass
        search's lowest of all is checked again at tighter and at MATLAB-default-like
        tolerances, and its responses are drawn densely sampled in
        the units of `theta`. The search is cached in `worst_<channel>.json` and the dense
        responses in `worst_<channel>_dense.json`; the report and figure go to
        `worst_<channel>_report.json` and `worst_<channel>_responses`, and what was drawn
        is recorded in `worst_<channel>_figures.json` (as `fitmap_figures.json`).

        **Arguments:**

        - `channel`: an output channel of `CHANNELS`, or "min" (the lowest over channels).
        - `theta`: the dimensional θ whose units the response figure uses (only the
          drawing, not the search); by default `EXPERIMENT_THETA`.
        - `sample`: the certificate's sample size (see `certify`).
        - `max_iterations`: the iteration cap of each input's direct search (its starts
          advance together).
        - `formats`: the figure formats, of "png" and "svg"; a format not drawn loses its
          old file.
        - `reuse`: return the report recorded as up to date, figures and all, for the same
          file, search, θ, uncertainty and formats, instead of drawing again (the report's
          way).
        - `gradient`: run the gradient search as well as the compass search.

        **Returns:** a JSON-ready report: the grid and refined worst points (overall and per
        input), the FIT changes at the other tolerances, the largest displacement error
        (mm) and when (s), the numerical uncertainty, the figures written.

        **Raises:** `AnalysisError` if `channel` or a format is unknown, a target is foreign
        (see `refuse_foreign`), the channel's FIT is undefined everywhere, or a file cannot
        be written.
        """
        if channel not in CHANNEL_CHOICES:
            raise AnalysisError(
                f"--channel {channel!r} is unknown; choose one of {', '.join(CHANNEL_CHOICES)}"
            )
        formats = fitmap.check_formats(formats)
        self.refuse_foreign(self.worst_targets(channel), "worst")
        with self.writing():
            return self._worst(
                channel, theta or EXPERIMENT_THETA, sample, max_iterations, formats, reuse,
                gradient,
            )  # fmt: skip

    def _worst(
        self,
        channel: str,
        theta: Theta,
        sample: int,
        max_iterations: int,
        formats: tuple[str, ...],
        reuse: bool,
        gradient: bool,
    ) -> dict[str, Any]:
        cert = self.certify(sample)
        search_key = _key(
            self.rf, channel=channel, max_iterations=max_iterations, gradient=gradient
        )
        search, _ = cached(
            self.out_dir / f"worst_{channel}.json",
            search_key,
            lambda: self._search(channel, max_iterations, gradient),
        )
        refined = search["refined_worst"]
        uncertainty = max(
            float(cert["uncertainty"] or 0.0), float(search["refined_tighter_change"] or 0.0)
        )
        statement = f"numerical FIT uncertainty ≤ {uncertainty:.3g} %"
        report_path = self.out_dir / f"worst_{channel}_report.json"
        drawn_key = {
            **search_key,
            "theta": theta.as_dict(),
            "statement": statement,
            "formats": list(formats),
            "look": responses.LOOK,
            "matplotlib": matplotlib.__version__,
        }
        drawn = stored(self._drawn_file(channel), drawn_key, None)
        if reuse and drawn and all(_stamp(self.out_dir / n) == st for n, st in drawn.items()):
            self.progress.stage(f"worst: the responses drawn before ({channel}), reused")
            out = json.loads(report_path.read_text(encoding="utf-8"))
            out["figures"] = [str(self._figure_file(channel, fmt)) for fmt in formats]
            return out
        ev_dense = self._dense_responses(channel, search_key, refined)
        r = responses.in_display_units(ev_dense, 0, theta)
        err_mm, t_err = r.max_error("s")
        star = to_star(theta)
        title = (
            f"worst case ({channel}): FIT {refined['fit']:.2f} % at (D*, A*, P*) = "
            f"({refined['D']:.3g}, {refined['A']:.3g}, {refined['P']:.3g}), "
            f"{refined['input_label']}\nmax displacement error {err_mm:.3g} mm; {statement}"
        )
        note = (
            f"conventional: dots, proposed: circles; dashed: T_e\nunits of θ with (D*, A*, P*) = "
            f"({float(star.D):.3g}, {float(star.A):.3g}, {float(star.P):.3g}), "
            f"L = {float(theta.L) * 1e3:g} mm, b = {float(theta.b) * 1e-6:g} MPa, "
            f"T_s = {float(scales(theta).time) * 1e3:.4g} ms"
        )
        self.progress.stage(f"worst: drawing the responses ({channel})")
        files = save(responses.draw(r, title, note), self._figure_file(channel, ""), formats)
        for fmt in set(FORMATS) - set(formats):
            self._figure_file(channel, fmt).unlink(missing_ok=True)  # out of date
        out = dict(search)
        out |= {
            "max_displacement_error_mm": err_mm,
            "max_displacement_error_time_s": t_err,
            "display_theta": theta.as_dict(),
            "numerical_uncertainty": uncertainty,
            "numerical_uncertainty_statement": statement,
            "certificate_uncertainty": cert["uncertainty"],
            "figures": [str(p) for p in files],
        }
        write_json(report_path, out)
        written = [report_path, *files]
        store(self._drawn_file(channel), drawn_key, {p.name: _stamp(p) for p in written})
        return out

    def _dense_responses(
        self, channel: str, search_key: dict[str, Any], refined: dict[str, Any]
    ) -> Evaluation:
        """The pair at the refined worst point, sampled `responses.DENSE_SAMPLES` times:
        re-solved, or read from `worst_<channel>_dense.json` when solved before."""
        point = [refined["input"], refined["D"], refined["A"], refined["P"]]

        def solve() -> dict[str, Any]:
            self.progress.stage(f"worst: re-solving the refined worst densely ({channel})")
            return self.evaluator(
                refined["input"],
                [refined["D"]],
                [refined["A"]],
                [refined["P"]],
                samples=responses.DENSE_SAMPLES,
            ).to_json()

        key = {**search_key, "point": point, "samples": responses.DENSE_SAMPLES}
        value, _ = cached(self._dense_file(channel), key, solve)
        return Evaluation.from_json(value)

    def _search(self, channel: str, max_iterations: int, gradient: bool) -> dict[str, Any]:
        rf = self.rf
        per_input = []
        for i in range(rf.n_inputs):
            if not rf.done[i].any():
                continue
            g = grid_worst(rf, channel, i)
            refined, _ = refine(
                rf,
                self.evaluator,
                channel,
                i,
                max_iterations=max_iterations,
                progress=self.progress,
            )
            entry = {"grid_worst": g, "refined_worst": refined}
            if gradient:
                entry["gradient_worst"] = refine_by_gradient(
                    rf, self.evaluator, channel, i, progress=self.progress
                )
                entry["comparison"] = compare_searches(rf, refined, entry["gradient_worst"])
            per_input.append(entry)
        overall = grid_worst(rf, channel)
        best = min(per_input, key=lambda e: e["refined_worst"]["fit"])
        refined = best["refined_worst"]
        by_gradient: dict[str, Any] = {}
        if gradient:
            lowest = min(per_input, key=lambda e: e["gradient_worst"]["fit"])["gradient_worst"]
            by_gradient = {
                "gradient_worst": lowest,
                "comparison": compare_searches(rf, refined, lowest),
            }
        checks = {}
        for key, tol in (("tighter", tighter(rf.job)), ("matlab", MATLAB_DEFAULTS)):
            self.progress.stage(f"worst: the refined worst at {tol.label} tolerances")
            ev = self.evaluator(
                refined["input"], [refined["D"]], [refined["A"]], [refined["P"]], tolerances=tol
            )
            checks[key] = float(channel_value(ev, channel)[0])
        return {
            "grid_worst": overall,
            "refined_worst": refined,
            "per_input": per_input,
            "refined_fit_tighter": checks["tighter"],
            "refined_tighter_change": abs(checks["tighter"] - refined["fit"]),
            "refined_fit_matlab": checks["matlab"],
            "refined_matlab_change": abs(checks["matlab"] - refined["fit"]),
            **by_gradient,
        }
