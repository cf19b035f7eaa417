"""`cylsweep report`: one self-contained HTML page of a sweep and its analysis.

The page holds the config, the grid and existence statistics, the share of the space with
FIT > 90 %, the worst-case table, the certificate, the heatmaps and the worst-case figure,
timings and provenance. It runs the fitmap and worst steps into the report's directory (they
reuse cached results there), then embeds their PNG figures. Every text from the config or
the file goes through `html.Page`, which escapes it; the page's CSP forbids scripts.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from cylsweep.analysis.certificate import verdict
from cylsweep.analysis.commands import Session
from cylsweep.analysis.fitmap import CHANNEL_TITLES, figure_stem
from cylsweep.analysis.html import Page
from cylsweep.analysis.sobol import DEFAULT_BASE
from cylsweep.analysis.summary import undefined_text
from cylsweep.codes import Status
from cylsweep.errors import AnalysisError
from cylsweep.model.equations import MODELS
from cylsweep.model.params import Theta
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.store.reader import AXES, CHANNEL_CHOICES


def _status_table(session: Session) -> tuple[list[str], list[list[Any]]]:
    rf = session.rf
    labels = {int(s): s.label for s in Status}
    header = ["model", "input", *[labels[c] for c in sorted(labels)]]
    rows = []
    for m, model in enumerate(MODELS):
        for i in range(rf.n_inputs):
            codes = rf.status[m, i][rf.done[i]]
            rows.append(
                [model, rf.input_label(i), *[int(np.sum(codes == c)) for c in sorted(labels)]]
            )
    keep = [k for k in range(2, len(header)) if any(r[k] for r in rows)]
    return [header[0], header[1], *[header[k] for k in keep]], [
        [r[0], r[1], *[r[k] for k in keep]] for r in rows
    ]


def _worst_rows(worst: dict[str, Any]) -> list[list[Any]]:
    rows = []
    for e in worst["per_input"]:
        for kind in ("grid_worst", "refined_worst"):
            w = e[kind]
            rows.append(
                [
                    w["input_label"],
                    "grid" if kind == "grid_worst" else "direct search",
                    w["channel"],
                    w["D"],
                    w["A"],
                    w["P"],
                    w["fit"],
                    ", ".join(f"{m}: {s}" for m, s in w["status"].items()),
                ]
            )
    return rows


def build(
    session: Session, theta: Theta | None = None, sample: int = 64, sobol_base: int = DEFAULT_BASE
) -> Page:
    rf = session.rf
    stats = session.fitmap(sample=sample, reuse=True)  # the maps fitmap drew, if up to date
    worst = session.worst(theta=theta, sample=sample, reuse=True)  # likewise
    cert = session.certify(sample)
    sensitivity = session.sobol(base=sobol_base)
    page = Page(f"cylsweep report: {rf.job.name}")
    page.paragraph(
        f"Result file {rf.path.name}: {int(rf.done.sum())} of {rf.done.size} points done "
        f"(inputs x D* x A* x P*). FIT of the {rf.attrs.get('fit_candidate', 'proposed')} "
        f"model against the {rf.attrs.get('fit_reference', 'conventional')} model. "
        f"{stats['numerical_uncertainty']}."
    )

    page.heading("Grid and existence")
    page.table(
        ["axis", "points", "min", "max", "spacing"],
        [_axis_row(rf, a) for a in AXES],
        caption="grid",
    )
    header, rows = _status_table(session)
    page.table(header, rows, caption="how the solves ended (points per status)")
    page.table(
        ["input", "both models exist over the whole test period"],
        [[e["label"], f"{100 * e['exists_whole_period']:.1f} %"] for e in stats["inputs"]],
    )

    page.heading("FIT over the space")
    fit_rows = []
    for e in [*stats["inputs"], {"label": "all inputs", "channels": stats["all_inputs"]}]:
        for c in CHANNEL_CHOICES:
            s = e["channels"][c]
            fit_rows.append(
                [
                    e["label"],
                    c,
                    s.get("fraction_above_90", float("nan")) * 100,
                    s.get("min", float("nan")),
                    s.get("median", float("nan")),
                    s.get("max", float("nan")),
                    s.get("defined", 0),
                    undefined_text(s) or "none",
                ]
            )
    page.table(
        [
            "input",
            "channel",
            "FIT > 90 % [% of defined points]",
            "min",
            "median",
            "max",
            "defined",
            "undefined (why)",
        ],
        fit_rows,
        caption="share of the points with a FIT that have FIT > 90 %, the FIT's spread [%], "
        "and the done points without a FIT, counted by reason",
    )

    page.heading("Worst case")
    page.table(
        ["input", "found by", "channel", "D*", "A*", "P*", "FIT [%]", "status"],
        _worst_rows(worst),
        caption=f"lowest FIT per input; {worst['numerical_uncertainty_statement']}",
    )
    page.paragraph(
        f"Overall refined worst: FIT {worst['refined_worst']['fit']:.3f} % "
        f"(grid worst {worst['grid_worst']['fit']:.3f} %). Re-solved there at 100x tighter "
        f"tolerances: {worst['refined_fit_tighter']:.3f} %; at MATLAB-default-like tolerances: "
        f"{worst['refined_fit_matlab']:.3f} %. Largest displacement difference in experiment "
        f"units: {worst['max_displacement_error_mm']:.3g} mm."
    )
    _image(page, Path(worst["figures"][0]), "time responses at the worst case")

    page.heading("Which parameter drives the loss")
    names = sensitivity["coordinates"]
    page.table(
        ["input", "coordinate", "first order S1", "total ST"],
        [
            [
                entry["input_label"],
                name,
                f"{entry['indices'][name]['S1']:.3f} ± {entry['indices'][name]['S1_conf']:.3f}",
                f"{entry['indices'][name]['ST']:.3f} ± {entry['indices'][name]['ST_conf']:.3f}",
            ]
            for entry in sensitivity["inputs"]
            for name in sorted(names, key=lambda n, e=entry: -e["indices"][n]["ST"])
        ],
        caption=(
            f"Sobol indices of the FIT ({sensitivity['channel']}) over the box, with 95 % "
            "intervals (Saltelli sample on a Sobol sequence, "
            f"{sensitivity['inputs'][0]['indices']['points']} solves per input; blocks with "
            "an undefined FIT left out: "
            + ", ".join(str(e["indices"]["blocks_undefined"]) for e in sensitivity["inputs"])
            + "). S1: the share of the FIT's variance a coordinate explains alone; ST: the "
            "share it takes part in, interactions included"
        ),
    )

    page.heading("Numerical certificate")
    page.paragraph(verdict(cert))
    page.table(
        ["re-solve", "method", "rtol", "atol", "max |ΔFIT|", "p95 |ΔFIT|", "existence changes"],
        [
            [
                cert[k]["tolerances"]["label"],
                cert[k]["tolerances"]["method"],
                cert[k]["tolerances"]["rtol"],
                cert[k]["tolerances"]["atol"],
                _num(cert[k]["max"]),
                _num(cert[k]["p95"]),
                cert[k]["existence_changes"],
            ]
            for k in ("tighter", "matlab")
        ],
        caption=f"FIT changes [%] over {cert['sample']['points']} re-solved points "
        f"(seed {cert['sample']['seed']}), against the sweep's "
        f"{cert['sweep_solver']['method']} at rtol {cert['sweep_solver']['rtol']:g}",
    )

    page.heading("FIT heatmaps")
    for i in range(rf.n_inputs):
        for c in CHANNEL_CHOICES:
            _image(
                page,
                figure_stem(session.out_dir, c, i).with_suffix(".png"),
                f"FIT map, {CHANNEL_TITLES[c]}, {rf.input_label(i)}",
            )

    page.heading("Config")
    page.preformatted(str(rf.attrs.get("config_yaml", "")))

    page.heading("Timings and provenance")
    history = json.loads(rf.attrs.get("run_history", "[]"))
    page.definition_list(
        [
            ("sweep wall time [s]", _num(rf.attrs.get("wall_time_s"))),
            ("trajectories per second", _num(rf.attrs.get("trajectories_per_s"))),
            ("created", rf.attrs.get("created", "")),
            ("git commit", rf.attrs.get("git_commit", "")),
            ("cpu", rf.attrs.get("cpu", "")),
            ("devices", rf.attrs.get("devices", "")),
            ("executor", f"{rf.attrs.get('executor', 'local')} {rf.attrs.get('cluster', '')}"),
            ("FIT method", rf.attrs.get("fit_method", "")),
            ("config hash", rf.config_hash),
        ]
    )
    if history:
        page.table(
            ["finished", "tiles", "points", "wall [s]", "resumed", "executor", "failed tiles"],
            [
                [
                    h["finished"],
                    h["tiles"],
                    h["points"],
                    h["wall_s"],
                    h["resumed"],
                    h.get("executor", "local"),
                    h.get("failed_tiles", 0),
                ]
                for h in history
            ],
            caption="runs that wrote this file",
        )
    versions = json.loads(rf.attrs.get("versions", "{}"))
    page.table(["package", "version"], sorted(versions.items()), caption="versions")
    return page


def _axis_row(rf: Any, axis: str) -> list[Any]:
    values = getattr(rf, axis)
    return [f"{axis}*", len(values), float(values.min()), float(values.max()), rf.spacing[axis]]


def _num(x: Any) -> float:
    return float("nan") if x is None else float(x)


def _image(page: Page, png: Path, alt: str) -> None:
    if not png.exists():
        raise AnalysisError(f"{png}: figure missing after it was drawn; check the disk")
    page.image(png.read_bytes(), alt=alt, caption=alt)


#: What marks an HTML file as a report of this command (the page's title starts so).
REPORT_MARKERS = ("<title>cylsweep report: ",)


def write(
    results: str | Path,
    html_path: str | Path,
    theta: Theta | None = None,
    sample: int = 64,
    overwrite: bool = False,
    progress: ProgressMeter = NO_PROGRESS,
    sobol_base: int = DEFAULT_BASE,
) -> Path:
    """Write the report of `results` to `html_path`, and the steps' outputs beside it
    (`sobol_base`: the Sobol indices' base samples per input, `cylsweep.analysis.sobol`).

    An existing file there is replaced if it is an output of the report or of its steps, any
    other file only if `overwrite`; checked before any work. `progress` is told the stages.
    """
    html_path = Path(html_path)
    if html_path.is_dir():
        raise AnalysisError(f"-o {html_path} is a directory; give the report's file name")
    if html_path.suffix.lower() not in {".html", ".htm"}:
        raise AnalysisError(f"-o {html_path}: the report is HTML; give a name ending in .html")
    session = Session(
        results, html_path.parent if str(html_path.parent) else Path("."), overwrite, progress
    )
    targets = (
        {html_path: REPORT_MARKERS}
        | session.fitmap_targets()
        | session.worst_targets("min")
        | session.sobol_targets("min")
    )
    session.refuse_foreign(targets, "report")
    with session.writing():
        page = build(session, theta=theta, sample=sample, sobol_base=sobol_base)
        session.progress.stage("report: writing the page")
        return page.write(html_path)
