"""The Python API as a script meets it: what `dir(cylsweep)` offers, what `import *` gives, the
types its lazy names declare, its errors for bad input (each a `CylsweepError`, in the caller's
terms, never a command-line flag) and the one spelling of every status label."""

from __future__ import annotations

import ast
import inspect
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import cylsweep as cs
from cylsweep.errors import AnalysisError, ParameterError, StoreError, in_python_terms
from cylsweep.solve.status import Status

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "cylsweep"
REFERENCE = ROOT / "results" / "reference"
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "src")}

#: What tab completion must offer.
PUBLIC = {
    "sweep",
    "open",
    "show",
    "fit_map",
    "to_si",
    "simulate",
    "Simulation",
    "Status",
    "Theta",
    "ThetaStar",
    "Sine",
    "SolverSettings",
    "CylsweepError",
    "ParameterError",
    "EXPERIMENT_THETA",
    "CHANNELS",
    "MODELS",
}

#: A command-line option in a message: `--resume`, `-o`.
FLAG = re.compile(r"(?<![\w-])(--[a-z][a-z-]*|-o)(?![\w-])")


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=120
    )


def test_dir_offers_the_whole_api_and_star_import_leaves_the_builtin_open_alone():
    ran = _python(
        """
import builtins, json, sys
import cylsweep as cs
names = dir(cs)
import_loaded = sorted(m for m in ("jax", "xarray", "matplotlib") if m in sys.modules)
from cylsweep import *
print(json.dumps({
    "dir": names,
    "all": cs.__all__,
    "loaded": import_loaded,
    "open_is_builtin": open is builtins.open,
    "sweep_is_star_imported": sweep is cs.sweep,
    "cs_open": f"{cs.open.__module__}.{cs.open.__name__}",
}))
"""
    )
    assert ran.returncode == 0, ran.stderr
    out = json.loads(ran.stdout)
    assert set(out["dir"]) >= PUBLIC, PUBLIC - set(out["dir"])
    assert out["dir"] == sorted(out["dir"])
    assert "open" not in out["all"] and "open" in out["dir"]
    assert out["loaded"] == []  # neither dir() nor the import started JAX, xarray or matplotlib
    assert out["open_is_builtin"] and out["sweep_is_star_imported"]
    assert out["cs_open"] == "cylsweep.store.dataset.open_results"


def _type_checking_imports() -> dict[str, tuple[str, str]]:
    """name -> (module, attribute) of `cylsweep/__init__.py`'s `if TYPE_CHECKING:` block."""
    tree = ast.parse((SRC / "__init__.py").read_text())
    found: dict[str, tuple[str, str]] = {}
    for node in tree.body:
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom), ast.dump(imp)
                for alias in imp.names:
                    found[alias.asname or alias.name] = (imp.module, alias.name)
    return found


def test_type_checkers_see_every_lazy_name_and_the_functions_return_precise_types():
    assert _type_checking_imports() == cs._LAZY
    assert set(cs._LAZY) <= set(dir(cs))
    expected = {
        cs.sweep: "xr.Dataset",
        cs.show: "Figure",
        cs.fit_map: "Figure",
        cs.simulate: "Simulation",
    }
    for function, annotation in expected.items():
        assert inspect.signature(function).return_annotation == annotation, function.__name__


SIMULATE_BAD = [
    ({"model": "prop"}, "model='prop'", "conventional, proposed"),
    ({"model": "conventional", "coordinates": "volume"}, "coordinates='volume'", "pressure"),
    ({"theta": 3}, "theta must be", "ThetaStar"),
    ({"signal": "sine"}, "signal must be", "Sine"),
    ({"samples": 1}, "samples must be", ">= 2"),
    ({"samples": "many"}, "samples must be", ">= 2"),
    ({"duration": "long"}, "duration must be", "positive"),
    ({"initial": "resting"}, "initial state 'resting'", "'paper', 'balanced'"),
    ({"initial": [0, 0, "x", 1]}, "initial state", "4 finite numbers"),
    ({"settings": {"rtol": 1e-6}}, "settings must be", "SolverSettings"),
]


@pytest.mark.parametrize(("change", "names", "choices"), SIMULATE_BAD)
def test_bad_arguments_to_simulate_are_parameter_errors_naming_the_choices(change, names, choices):
    args = {"model": "proposed", "theta": cs.EXPERIMENT_THETA, "signal": cs.Sine(0.01, 1.0)}
    args.update(change)
    with pytest.raises(cs.CylsweepError) as raised:
        cs.simulate(args.pop("model"), args.pop("theta"), args.pop("signal"), **args)
    assert isinstance(raised.value, ParameterError)
    message = str(raised.value)
    assert names in message and choices in message
    assert "\n" not in message and not FLAG.search(message)


@pytest.fixture
def coarse(tmp_path):
    """A copy of the committed reference result and its job, writing to the copy."""
    shutil.copy(REFERENCE / "coarse.h5", tmp_path / "coarse.h5")
    shutil.copy(REFERENCE / "coarse.yaml", tmp_path / "coarse.yaml")
    return tmp_path


def _refusal(call) -> str:
    with pytest.raises(cs.CylsweepError) as raised:
        call()
    message = str(raised.value)
    assert "\n" not in message and not FLAG.search(message), message
    return message


def test_show_and_fit_map_speak_in_their_arguments_terms(coarse):
    path = coarse / "coarse.h5"
    message = _refusal(lambda: cs.show(path, 0.01, 0.5, 0.1, input=3))
    assert message == "input=3 is out of range: the file has inputs 0 to 1"
    assert "input='first'" in _refusal(lambda: cs.show(path, 0.01, 0.5, 0.1, input="first"))
    assert "(-1.0, 0.5, 0.1)" in _refusal(lambda: cs.show(path, -1, 0.5, 0.1))
    assert "input=5 is out of range" in _refusal(lambda: cs.fit_map(path, input=5))
    message = _refusal(lambda: cs.fit_map(path, "x"))
    assert "'x'" in message and "s, v, p_cap, p_rod, f, min" in message
    with pytest.raises(AnalysisError):
        cs.fit_map(path, "x")


def test_the_command_line_keeps_its_flags_for_the_same_refusal(coarse):
    from cylsweep.analysis.show import point

    with pytest.raises(AnalysisError, match=r"^--input 3: the file has inputs 0 to 1$"):
        point(coarse / "coarse.h5", 0.01, 0.5, 0.1, input=3)


def test_sweep_refusals_name_its_arguments_not_the_commands_flags(coarse):
    job, output = coarse / "coarse.yaml", str(coarse / "coarse.h5")

    def sweep(**keys):
        return lambda: cs.sweep(job, output=output, progress=False, **keys)

    message = _refusal(sweep())
    assert "exists; use resume=True" in message and "overwrite=True" in message
    assert "output=PATH" in message
    message = _refusal(sweep(resume=True, samples=3))  # another config than the file's
    assert "different config" in message and "overwrite=True" in message
    with pytest.raises(ParameterError, match="resume=True and overwrite=True"):
        cs.sweep(job, output=output, resume=True, overwrite=True, progress=False)
    with pytest.raises(ParameterError, match="resume must be True or False, got 'yes'"):
        cs.sweep(job, output=output, resume="yes", progress=False)
    assert "max_disk" in _refusal(sweep(max_disk=-1))
    assert "max_memory" in _refusal(sweep(max_memory="lots"))
    assert "job must be" in _refusal(lambda: cs.sweep(42))


def test_every_flag_in_the_messages_the_api_reaches_has_python_words():
    """The library's messages name command-line options; `in_python_terms` must reword each
    one that `sweep`, `show` and `fit_map` can raise (a new flag in a message fails here)."""
    modules = [
        "store/choose.py",
        "store/resume_check.py",
        "store/writer.py",
        "run/sizing.py",
        "run/runner.py",
        "run/arguments.py",
        "faces/api.py",
        "store/reader.py",
        "analysis/show.py",
    ]
    checked = 0
    for module in modules:
        tree = ast.parse((SRC / module).read_text())
        docstrings = {
            id(node.body[0].value)
            for node in ast.walk(tree)
            if isinstance(node, ast.Module | ast.FunctionDef | ast.ClassDef)
            and node.body
            and isinstance(node.body[0], ast.Expr)
        }
        for node in ast.walk(tree):
            if id(node) in docstrings:
                continue
            if isinstance(node, ast.JoinedStr):
                text = "".join(v.value if isinstance(v, ast.Constant) else "0" for v in node.values)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                text = node.value
            else:
                continue
            if FLAG.search(text):
                checked += 1
                assert not FLAG.search(in_python_terms(text)), (module, text)
    assert checked >= 10  # the messages are there to be checked


def test_rewording_keeps_the_errors_class():
    from cylsweep.errors import python_terms

    with pytest.raises(StoreError, match=r"^f.h5 exists; use resume=True$"), python_terms():
        raise StoreError("f.h5 exists; use --resume")


def test_a_status_has_one_spelling_in_status_label_the_file_and_the_command_line():
    with h5py.File(REFERENCE / "coarse.h5", "r") as f:
        attrs = f["status"].attrs
        meanings = str(attrs["flag_meanings"]).split()
        values = [int(v) for v in attrs["flag_values"]]
        stored = {int(c) for c in np.unique(f["status"][...])}
    assert meanings == [Status(v).label for v in values]  # files already written read the same
    assert all(Status(v).flag_meaning == Status(v).label for v in values)
    assert any(Status(c).is_left_domain for c in stored)  # so the CLI below prints one
    ran = subprocess.run(
        [sys.executable, "-m", "cylsweep", "summary", str(REFERENCE / "coarse.h5")],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=300,
    )
    assert ran.returncode == 0, ran.stderr
    printed = set(
        re.findall(r"\b(left_domain\S*|completed|stalled|max_steps|solver_failure)\b", ran.stdout)
    )
    assert printed == {Status(c).label for c in stored}
    assert "left_domain:" not in ran.stdout
    from cylsweep.cli import format

    summary = {
        "D": 0.01,
        "A": 0.5,
        "P": 0.1,
        "input": 0,
        "source": "stored",
        "fit": {"s": 99.0},
        "status": {"conventional": Status(3).label, "proposed": Status(0).label},
        "t_e": {"conventional": 1.0, "proposed": 2.0},
        "files": [],
    }
    assert "conventional: left_domain_p_cap_min at t_e*" in format.point(summary)
