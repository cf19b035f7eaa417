"""The three experiment commands as library calls; `cli.py` only parses and prints."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from cylsweep.analysis.cache import write_json
from cylsweep.analysis.figures import VECTOR_FORMAT
from cylsweep.config.info import load_info_config
from cylsweep.errors import ExperimentError
from cylsweep.experiment import data
from cylsweep.experiment.config import load_synth_config
from cylsweep.experiment.figures import validation_figure
from cylsweep.experiment.identify import identify, parse_free
from cylsweep.experiment.synth import generate
from cylsweep.experiment.validate import validate
from cylsweep.model.params import THETA_FIELDS, THETA_UNITS, Theta
from cylsweep.runtime.outputs import refuse_existing, refuse_foreign, replacing, writing_into

FIGURE_FORMATS = ("png", VECTOR_FORMAT)
#: Top-level keys of validation.json: what tells an earlier output of `validate` apart.
VALIDATION_KEYS = ("data", "fit", "models")


def default_output_dir(data_path: str | Path) -> Path:
    """results/experiment/<data file name without its suffixes>/"""
    return Path("results") / "experiment" / Path(data_path).name.split(".")[0]


def run_validate(
    config: str | Path,
    data_path: str | Path,
    out_dir: str | Path | None,
    overwrite: bool = False,
) -> dict:
    """Both models against the data: FIT table, figure and JSON in `out_dir`.

    Replaces its own earlier outputs there; any other file of those names only if `overwrite`.
    """
    theta = load_info_config(config).theta.to_theta()
    out = Path(out_dir) if out_dir is not None else default_output_dir(data_path)
    _refuse_file_as_directory(out)
    targets = {out / "validation.json": VALIDATION_KEYS}
    targets |= {out / f"validation.{ext}": () for ext in FIGURE_FORMATS}
    refuse_foreign(targets, overwrite, ExperimentError, "validate")
    measurement = data.load(data_path)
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
) -> dict:
    """Identify θ_free, write `identified.yaml` and `identify.json`, and validate the result.

    An earlier identification there (either file) is replaced only if `overwrite`: the
    identified config is a file a user may have edited.
    """
    theta0 = load_info_config(config).theta.to_theta()
    names = parse_free(free)
    out = Path(out_dir) if out_dir is not None else default_output_dir(data_path)
    _refuse_file_as_directory(out)
    identified, record = out / "identified.yaml", out / "identify.json"
    for target in (identified, record):
        refuse_existing(target, overwrite, ExperimentError, "file")
    measurement = data.load(data_path)
    crossval = data.load(crossval_path) if crossval_path is not None else None
    result = identify(theta0, measurement, names, model=model)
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
    config: str | Path, output: str | Path, experiment: str | None, overwrite: bool = False
) -> dict:
    """Generate one synthetic experiment of `config` and write it to `output`.

    An existing `output` is replaced only if `overwrite`; it is checked before the work.
    """
    output = Path(output)
    refuse_existing(output, overwrite, ExperimentError, "data file (.csv, .csv.gz or .h5)")
    cfg = load_synth_config(config)
    name = experiment or next(iter(cfg.synth.experiments))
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
