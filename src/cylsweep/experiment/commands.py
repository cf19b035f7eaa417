"""The three experiment commands as library calls; `cli.py` only parses and prints.

What solves and draws (JAX, matplotlib) is imported once the config, the options, the
targets and the data have been checked, so that an error in them answers at once
(docs/performance.md).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from cylsweep.config.info import load_info_config
from cylsweep.errors import ExperimentError
from cylsweep.experiment import data
from cylsweep.experiment.config import load_synth_config, parse_free
from cylsweep.names import THETA_FIELDS, THETA_UNITS, VECTOR_FORMAT
from cylsweep.plumbing.json_cache import write_json
from cylsweep.plumbing.outputs import (
    default_output_dir,
    refuse_existing,
    refuse_foreign,
    replacing,
    writing_into,
)
from cylsweep.progress import NO_PROGRESS, ProgressMeter

if TYPE_CHECKING:
    from cylsweep.model.params import Theta

FIGURE_FORMATS = ("png", VECTOR_FORMAT)
#: Top-level keys of validation.json: what tells an earlier output of `validate` apart.
VALIDATION_KEYS = ("data", "fit", "models")


def run_validate(
    config: str | Path,
    data_path: str | Path,
    out_dir: str | Path | None,
    overwrite: bool = False,
    before_jax: Callable[[], None] = lambda: None,
) -> dict:
    """Both models against measured data: `cylsweep validate`.

    Each model is simulated from the measured initial state under the measured spool input,
    and its FIT against the data is tabulated per channel over the time both models exist.
    Writes `validation.json` and the figure `validation.png`/`.svg` into the output
    directory, replacing its own earlier outputs there; any other file of those names only
    if `overwrite`. The targets are checked before the data are read.

    **Arguments:**

    - `config`: a YAML file with a `theta` block, dimensional θ in SI units
      (`cylsweep.config.info.load_info_config`).
    - `data_path`: the measured data, CSV, CSV.gz or HDF5 (`cylsweep.experiment.data`).
    - `out_dir`: the directory to write into; by default
      `results/experiment/<data file name>/`.
    - `overwrite`: let it replace files that are not its own earlier outputs.
    - `before_jax`: called once the inputs are checked, before JAX is imported (the command
      line turns on the compilation cache there).

    **Returns:** the summary written to `validation.json`: per model its end status and
    FIT table, the samples in the fit, θ, the config, the figures written.

    **Raises:** `ConfigError` if `config` cannot be used; `ExperimentError` if the data
    cannot be used, the output directory is a file, a target is foreign, or a file cannot
    be written.
    """
    block = load_info_config(config).theta
    out = (
        Path(out_dir) if out_dir is not None else default_output_dir(data_path, under="experiment")
    )
    _refuse_file_as_directory(out)
    targets = {out / "validation.json": VALIDATION_KEYS}
    targets |= {out / f"validation.{ext}": () for ext in FIGURE_FORMATS}
    refuse_foreign(targets, overwrite, ExperimentError, "validate")
    measurement = data.load(data_path)
    before_jax()
    from cylsweep.experiment.figures import validation_figure
    from cylsweep.experiment.validate import validate

    theta = block.to_theta()
    result = validate(theta, measurement)
    summary = result.summary() | {"config": str(config), "theta": theta.as_dict()}
    with writing_into(out, ExperimentError):
        figures = validation_figure(result, out / "validation")
        summary["figures"] = [str(p) for p in figures]
        write_json(out / "validation.json", summary)
    return summary


def _refuse_file_as_directory(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ExperimentError(f"-o {out}: exists and is not a directory")


def theta_config_text(theta: Theta, header: str, extra: dict[str, Any]) -> str:
    """A YAML config with a theta: block that `info` and `validate` accept."""
    lines = [f"# {line}" for line in header.splitlines()]
    lines.append("theta:")
    for name in THETA_FIELDS:
        lines.append(f"  {name}: {float(getattr(theta, name))!r}    # {THETA_UNITS[name]}")
    body = yaml.safe_dump(extra, sort_keys=False, default_flow_style=None, width=100)
    return "\n".join(lines) + "\n" + body


def run_identify(
    config: str | Path,
    data_path: str | Path,
    free: str,
    crossval_path: str | Path | None,
    out_dir: str | Path | None,
    model: str = "proposed",
    overwrite: bool = False,
    progress: ProgressMeter = NO_PROGRESS,
    before_jax: Callable[[], None] = lambda: None,
) -> dict:
    """Estimate some parameters of θ from measured data: `cylsweep identify`.

    A least-squares fit of the parameters `free` of one model to the data, starting from
    the θ of `config`, the others held at their values there. The identified θ is written as
    `identified.yaml`, a config that `info` and `validate` accept, and the estimates, their
    standard errors and the FIT of the identified model (on the data and on `crossval_path`)
    as `identify.json`. Either file existing is refused unless `overwrite`: the identified
    config is a file a user may have edited. The targets are checked before the work.

    **Arguments:**

    - `config`: a YAML file with a `theta` block, the starting θ (SI units).
    - `data_path`: the measured data to fit, CSV, CSV.gz or HDF5.
    - `free`: the θ fields to estimate, comma-separated, e.g. "D,b,C".
    - `crossval_path`: other measured data on which to report the identified FIT, or None.
    - `out_dir`: the directory to write into; by default
      `results/experiment/<data file name>/`.
    - `model`: the model fitted, "proposed" or "conventional".
    - `overwrite`: let it replace an existing `identified.yaml` or `identify.json`.
    - `progress`: the meter (`cylsweep.progress.ProgressMeter`) told, as stages, what is
      being done (reading, the fit, validation).
    - `before_jax`: called once the inputs are checked, before JAX is imported (the command
      line turns on the compilation cache there).

    **Returns:** the summary written to `identify.json`.

    **Raises:** `ConfigError` if `config` cannot be used; `ExperimentError` if `free` names
    an unknown or repeated field, `model` is unknown, the data cannot be used (or a channel
    is constant), the output directory is a file, a target exists without `overwrite`, or
    a file cannot be written.
    """
    block = load_info_config(config).theta
    names = parse_free(free)
    out = (
        Path(out_dir) if out_dir is not None else default_output_dir(data_path, under="experiment")
    )
    _refuse_file_as_directory(out)
    identified, record = out / "identified.yaml", out / "identify.json"
    for target in (identified, record):
        refuse_existing(target, overwrite, ExperimentError, "file")
    progress.stage(f"reading {data_path}")
    measurement = data.load(data_path)
    crossval = data.load(crossval_path) if crossval_path is not None else None
    before_jax()
    from cylsweep.experiment.identify import identify
    from cylsweep.experiment.validate import validate

    theta0 = block.to_theta()
    progress.stage(
        f"Levenberg–Marquardt on {len(measurement.time)} samples, free {', '.join(names)} "
        "(the first run compiles the model and its Jacobian)"
    )
    result = identify(theta0, measurement, names, model=model)
    progress.stage(f"validating the identified θ ({result.iterations} steps)")
    summary = result.summary() | {"config": str(config), "data": str(data_path)}
    summary["fit"] = validate(result.theta, measurement).fit
    if crossval is not None:
        summary["crossval_data"] = str(crossval_path)
        summary["crossval_fit"] = validate(result.theta, crossval).fit
    extra = {
        "identified": {
            "model": model,
            "data": str(data_path),
            "free": list(names),
            "standard_error": result.standard_error,
            "converged": result.converged,
        }
    }
    header = (
        f"θ identified by `cylsweep identify {config} --data {data_path} --free {','.join(names)}`"
        f"\n(the {model} model; the other parameters are those of {config})."
    )
    summary["identified_config"] = str(identified)
    with writing_into(out, ExperimentError):
        with replacing(identified) as tmp:
            tmp.write_text(theta_config_text(result.theta, header, extra), encoding="utf-8")
        write_json(record, summary)
    return summary


def run_synth(
    config: str | Path,
    output: str | Path,
    experiment: str | None,
    overwrite: bool = False,
    before_jax: Callable[[], None] = lambda: None,
) -> dict:
    """Generate one synthetic experiment and write it as a data file: `cylsweep synth`.

    The measurement is simulated from the θ and the `synth.experiments` entry of `config`
    (`cylsweep.experiment.synth.generate`), in the format its name asks for. An existing
    `output` is replaced only if `overwrite`; it is checked before the work.

    **Arguments:**

    - `config`: a YAML file with `theta` and `synth` blocks
      (`cylsweep.experiment.config.load_synth_config`).
    - `output`: the data file to write: `.csv`, `.csv.gz` or `.h5`.
    - `experiment`: the name of the experiment in `synth.experiments`; by default the
      first.
    - `overwrite`: let it replace an existing `output`.
    - `before_jax`: called once the inputs are checked, before JAX is imported (the command
      line turns on the compilation cache there).

    **Returns:** a dict: the `experiment`, the `output` path, its `samples`, `duration_s`
    and `sample_interval_s`.

    **Raises:** `ConfigError` if `config` cannot be used; `ExperimentError` if `output` is a
    directory or exists without `overwrite`, the experiment is unknown or its initial state
    is not valid, or the file cannot be written.
    """
    output = Path(output)
    refuse_existing(output, overwrite, ExperimentError, "data file (.csv, .csv.gz or .h5)")
    cfg = load_synth_config(config)
    name = experiment or next(iter(cfg.synth.experiments))
    before_jax()
    from cylsweep.experiment.synth import generate

    measurement = generate(cfg, name)
    comment = (
        f"synthetic experiment {name!r} of {Path(config).as_posix()} "
        f"(cylsweep synth {Path(config).as_posix()} --experiment {name})"
    )
    with writing_into(output.parent, ExperimentError):
        path = data.write(measurement, output, comment=comment)
    return {
        "experiment": name,
        "output": str(path),
        "samples": len(measurement.time),
        "duration_s": float(measurement.time[-1] - measurement.time[0]),
        "sample_interval_s": measurement.dt,
    }
