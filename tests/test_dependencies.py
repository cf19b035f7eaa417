"""The declared dependencies match what the code imports.

- Every third-party module that `src/cylsweep` imports is declared in pyproject.toml, in the
  runtime `dependencies` or in an extra.
- What a local sweep (`cylsweep run` with the local executor) loads needs no extra: the
  modules it imports at module level are runtime dependencies, and it imports neither `dask`
  nor `distributed` (they are the `cluster` extra's).
- The `test` extra installs what the tests import; a missing optional dependency names its
  extra.
"""

import ast
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "src" / "cylsweep"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
PROJECT = PYPROJECT["project"]
EXTRAS = PROJECT["optional-dependencies"]

#: Top-level import name -> (distribution, extra of it that provides the module, or None).
#: A new third-party import fails `test_every_import_is_declared` until it is added here and
#: declared in pyproject.toml.
IMPORT_TO_DIST = {
    "yaml": ("pyyaml", None),
    "h5py": ("h5py", None),
    "SALib": ("salib", None),
    "jax": ("jax", None),
    "jaxlib": ("jax", None),  # installed with jax
    "diffrax": ("diffrax", None),
    "equinox": ("equinox", None),
    "optimistix": ("optimistix", None),
    "lineax": ("lineax", None),
    "flatbuffers": ("flatbuffers", None),
    "numpy": ("numpy", None),
    "jaxtyping": ("jaxtyping", None),
    "matplotlib": ("matplotlib", None),
    "pydantic": ("pydantic", None),
    "rich": ("rich", None),
    "shtab": ("shtab", None),
    "xarray": ("xarray", None),
    "h5netcdf": ("h5netcdf", None),
    "scipy": ("scipy", None),
    "numba": ("numba", None),
    "dask": ("dask", None),
    "distributed": ("dask", "distributed"),
    "dask_jobqueue": ("dask-jobqueue", None),
    "cloudpickle": ("cloudpickle", None),
    "psutil": ("psutil", None),
    "IPython": ("ipython", None),
    "ipykernel": ("ipykernel", None),
    "nbclient": ("nbclient", None),
    "nbformat": ("nbformat", None),
    "cf_units": ("cf-units", None),
    "pytest": ("pytest", None),
    "hypothesis": ("hypothesis", None),
    "cryptography": ("cryptography", None),
}

#: What the local path must never load (the `cluster` extra).
CLUSTER_MODULES = ("dask", "distributed", "dask_jobqueue")


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirements(reqs: list[str]) -> dict[str, set[str]]:
    """Distribution name (normalized) -> the extras of it that `reqs` ask for."""
    out: dict[str, set[str]] = {}
    for req in reqs:
        m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(?:\[([^\]]*)\])?", req)
        assert m, f"cannot read the requirement {req!r}"
        extras = {_normalize(e) for e in (m.group(2) or "").split(",") if e.strip()}
        out.setdefault(_normalize(m.group(1)), set()).update(extras)
    return out


def _provides(reqs: dict[str, set[str]], module: str) -> bool:
    dist, extra = IMPORT_TO_DIST[module]
    dist = _normalize(dist)
    if dist in reqs and (extra is None or _normalize(extra) in reqs[dist]):
        return True
    # `distributed` may equally be required as a distribution of its own.
    return module == "distributed" and "distributed" in reqs


RUNTIME = _requirements(PROJECT["dependencies"])
ANY_EXTRA = _requirements(PROJECT["dependencies"] + [r for rs in EXTRAS.values() for r in rs])


def _third_party(module: str, first_party: set[str]) -> str | None:
    top = module.split(".")[0]
    if top in sys.stdlib_module_names or top == "__future__" or top in first_party:
        return None
    return top


def _imports(tree: ast.AST, module_level: bool) -> list[tuple[str, int]]:
    """(absolute module name, line) of the imports in `tree`; with `module_level`, only those
    that run when the module is imported: not in a function body, nor under
    `if TYPE_CHECKING:`."""
    found: list[tuple[str, int]] = []

    def visit(node: ast.AST) -> None:
        if module_level and isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            return
        if module_level and isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.extend((a.name, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.module, node.lineno))
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _third_party_imports(
    files: list[Path], module_level: bool, first_party: set[str]
) -> dict[str, list[str]]:
    """Third-party top-level module -> the places (`file:line`) that import it."""
    out: dict[str, list[str]] = {}
    for path in files:
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for name, line in _imports(tree, module_level):
            top = _third_party(name, first_party)
            if top is not None:
                out.setdefault(top, []).append(f"{path.relative_to(ROOT)}:{line}")
    return out


def test_every_import_is_declared():
    imports = _third_party_imports(sorted(SRC.rglob("*.py")), False, {"cylsweep"})
    assert {"jax", "numpy", "h5py", "lineax"} <= imports.keys()  # the walk found the code
    unknown = {m: w for m, w in imports.items() if m not in IMPORT_TO_DIST}
    assert not unknown, f"imports missing from IMPORT_TO_DIST (and maybe pyproject): {unknown}"
    undeclared = {m: w for m, w in imports.items() if not _provides(ANY_EXTRA, m)}
    assert not undeclared, f"imported but in no dependency list of pyproject.toml: {undeclared}"


def test_runtime_dependencies_and_extras():
    assert _provides(RUNTIME, "lineax")  # cylsweep.solve.pair_newton
    assert _provides(RUNTIME, "xarray") and _provides(RUNTIME, "h5netcdf")  # cylsweep.open
    for module in CLUSTER_MODULES:
        assert not _provides(RUNTIME, module), f"{module} belongs in the cluster extra"
        assert _provides(_requirements(EXTRAS["cluster"]), module), module
    # The private LocalCluster's TLS credentials (distributed's Security.temporary) need it.
    assert _provides(_requirements(EXTRAS["cluster"]), "cryptography")
    bench = _requirements(EXTRAS["bench"])
    assert _provides(bench, "scipy") and _provides(bench, "numba")
    # The README's test command installs `.[test]` alone: it must bring every extra's package,
    # but the notebook's front end (the tests run the notebook with nbclient, without it).
    test = _requirements(EXTRAS["test"])
    front_end = {"jupyterlab"}
    for name, reqs in EXTRAS.items():
        missing = {
            d: e
            for d, e in _requirements(reqs).items()
            if d not in front_end and (d not in test or not e <= test[d])
        }
        assert not missing, f"the test extra lacks these of the {name} extra: {missing}"
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert 'pip install -e ".[test]" && python -m pytest' in readme


def test_the_test_extra_installs_what_the_tests_import():
    tests = Path(__file__).resolve().parent
    helpers = {p.stem for p in tests.glob("*.py")}
    imports = _third_party_imports(sorted(tests.rglob("*.py")), False, {"cylsweep", *helpers})
    with_test = _requirements(PROJECT["dependencies"] + EXTRAS["test"])
    for module in ("nbclient", "nbformat", "ipykernel"):  # the example notebook's test
        assert _provides(with_test, module), module
    unknown = {m: w for m, w in imports.items() if m not in IMPORT_TO_DIST}
    assert not unknown, f"imports missing from IMPORT_TO_DIST (and maybe pyproject): {unknown}"
    missing = {m: w for m, w in imports.items() if not _provides(with_test, m)}
    assert not missing, f"the tests import these, which `.[test]` does not install: {missing}"


def test_install_hints_name_existing_extras():
    """Every `pip install ... [extra]` in a message of src/cylsweep names an extra that exists,
    and none tells the user to install a bare optional package."""
    hints = [
        (path.relative_to(ROOT), target)
        for path in sorted(SRC.rglob("*.py"))
        for target in re.findall(r"pip install (?:-e )?(\S+)", path.read_text(encoding="utf-8"))
    ]
    assert hints
    for where, target in hints:
        m = re.fullmatch(r"[(\"']*(?:cylsweep|\.)\[([\w,-]+)\][\"')]*", target)
        assert m, f"{where}: `pip install {target}` names no extra of cylsweep"
        for extra in m.group(1).split(","):
            assert extra in EXTRAS, f"{where}: `pip install {target}` names a missing extra"


def test_bench_without_scipy_names_the_bench_extra(monkeypatch, tmp_path):
    from cylsweep.bench.command import run_bench
    from cylsweep.errors import BenchError

    monkeypatch.setitem(sys.modules, "scipy", None)  # `import scipy` raises ImportError
    with pytest.raises(BenchError) as err:
        run_bench(quick=True, out_dir=tmp_path / "bench")
    message = str(err.value)
    assert "\n" not in message
    assert 'pip install "cylsweep[bench]"' in message


#: Run in a fresh interpreter: `cylsweep --help`, then `cylsweep run JOB` with the local
#: executor; writes what was loaded after each step as JSON to argv[2].
LOCAL_RUN = """
import json, sys
from cylsweep.cli.main import main

def loaded():
    return sorted({m.split(".")[0] for m in sys.modules})

seen = {"import": loaded()}
try:
    main(["--help"])
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
seen["help"] = loaded()
rc = main(["run", sys.argv[1], "--quiet"])
assert rc == 0, rc
seen["run"] = loaded()
seen["cylsweep"] = {
    name: getattr(mod, "__file__", None)
    for name, mod in sys.modules.items()
    if (name == "cylsweep" or name.startswith("cylsweep.")) and mod is not None
}
with open(sys.argv[2], "w") as f:
    json.dump(seen, f)
"""


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> dict:
    """What `cylsweep --help` and a tiny local sweep load, in a process of their own."""
    directory = tmp_path_factory.mktemp("local_run")
    job = {
        "name": "deps",
        "models": ["conventional", "proposed"],
        "grid": {
            "D": {"logspace": [-2, 0], "num": 2},
            "A": {"linspace": [0.6, 1.0], "num": 1},
            "P": {"logspace": [-2.5, -1.5], "num": 2},
        },
        "inputs": [{"kind": "sine", "amplitude": 0.01, "frequency": 0.15}],
        "duration": {"periods": 1},
        "samples": 20,
        "initial_state": "balanced",
        "solver": {"method": "tsit5", "rtol": 1.0e-6, "atol": 1.0e-8, "max_steps": 100000},
        "tile_size": 2,
        "executor": {"kind": "local"},
        "output": str(directory / "deps.h5"),
    }
    path = directory / "deps.yaml"
    path.write_text(yaml.safe_dump(job, sort_keys=False))
    seen = directory / "seen.json"
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    done = subprocess.run(
        [sys.executable, "-c", LOCAL_RUN, str(path), str(seen)],
        capture_output=True,
        text=True,
        env=env,
        cwd=directory,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    assert (directory / "deps.h5").is_file()
    return json.loads(seen.read_text())


def test_a_local_sweep_imports_no_cluster_module(local_run):
    for step in ("import", "help", "run"):
        loaded = [m for m in CLUSTER_MODULES if m in local_run[step]]
        assert not loaded, f"after {step}, the local path has loaded {loaded}"
    assert "h5py" in local_run["run"] and "jax" in local_run["run"]  # it did run a sweep


def test_the_local_path_needs_only_runtime_dependencies(local_run):
    files = sorted({Path(f).resolve() for f in local_run["cylsweep"].values() if f})
    assert any(f.name == "runner.py" for f in files)
    assert all(f.is_relative_to(SRC) for f in files), "the test runs another cylsweep"
    imports = _third_party_imports(files, True, {"cylsweep"})
    not_runtime = {m: w for m, w in imports.items() if not _provides(RUNTIME, m)}
    assert not not_runtime, f"the local path imports these from extras only: {not_runtime}"


@pytest.mark.parametrize("flags", [["--cluster", "local:2"], ["--executor", "slurm"]])
def test_a_cluster_run_without_the_cluster_extra_is_one_line(tmp_path, flags):
    job = tmp_path / "job.yaml"
    job.write_text(
        yaml.safe_dump(
            {
                "name": "no-extra",
                "grid": {
                    "D": {"values": [0.1]},
                    "A": {"values": [0.8]},
                    "P": {"values": [0.01]},
                },
                "inputs": [{"kind": "sine", "amplitude": 0.01, "frequency": 0.15}],
                "output": str(tmp_path / "no-extra.h5"),
            }
        )
    )
    hide = (
        "import sys\n"
        "for name in ('distributed', 'dask', 'dask_jobqueue'):\n"
        "    sys.modules[name] = None  # as if the `cluster` extra were not installed\n"
        "from cylsweep.cli.main import main\n"
        f"sys.exit(main(['run', {str(job)!r}, *{flags!r}]))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", hide],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
        timeout=300,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "cylsweep[cluster]"' in lines[0], lines
    assert not (tmp_path / "no-extra.h5").exists()
