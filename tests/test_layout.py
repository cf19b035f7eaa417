"""The package's layout: no import cycles, layers that import downwards only, no private
names imported across modules. Read from the source with `ast`, not from a running import."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "src" / "cylsweep"

#: Each subpackage (or top-level module) and the layer it sits in; a module may import from
#: its own layer's package and from lower layers only.
LAYERS = {
    "errors": 0,
    "names": 0,
    "codes": 0,
    "progress": 0,
    "plumbing": 0,
    "model": 1,
    "solve": 2,
    "config": 3,
    "plan": 4,
    "store": 5,
    "engine": 6,
    "run": 7,
    "analysis": 8,
    "experiment": 8,
    "bench": 9,
    "cli": 10,
    "faces": 10,
    "__init__": 10,
    "__main__": 11,
}


def _module_name(path: Path) -> str:
    parts = ["cylsweep", *path.relative_to(ROOT).with_suffix("").parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _imports(path: Path, *, top_level_only: bool) -> list[tuple[str, list[str]]]:
    """(module, names) of each `from cylsweep... import names` / `import cylsweep...`."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    out = []
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("cylsweep"):
            out.append((node.module, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names if a.name.startswith("cylsweep")]
    return out


def _targets(module: str, names: list[str]) -> list[str]:
    """The cylsweep modules an import statement loads (a package's `__init__` included)."""
    out = []
    parts = module.split(".")
    for i in range(2, len(parts) + 1):
        out.append(".".join(parts[:i]))
    for name in names:
        if f"{module}.{name}" in MODULES:
            out.append(f"{module}.{name}")
    return [m for m in out if m in MODULES]


def _graph() -> dict[str, set[str]]:
    graph = {}
    for name, path in MODULES.items():
        edges = set()
        for module, names in _imports(path, top_level_only=True):
            edges.update(_targets(module, names))
        edges.discard(name)
        graph[name] = edges
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_module_of_the_package_imports_itself_through_a_cycle():
    assert _cycles(_graph()) == []


def test_the_cycle_check_finds_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def _layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS[parts[1] if len(parts) > 1 else "__init__"]


def test_every_subpackage_has_a_layer():
    tops = {p.stem for p in ROOT.glob("*.py")} | {
        p.name for p in ROOT.iterdir() if p.is_dir() and p.name != "__pycache__"
    }  # not data files such as py.typed
    assert tops - set(LAYERS) == set()


@pytest.mark.parametrize("name", sorted(MODULES))
def test_a_module_imports_only_from_its_own_layer_or_below(name):
    mine = _layer(name)
    upward = sorted(
        {
            module
            for module, _ in _imports(MODULES[name], top_level_only=False)
            if module in MODULES and _layer(module) > mine and not name.startswith(module)
        }
    )
    assert upward == [], f"{name} (layer {mine}) imports upwards"


def test_the_analysis_layer_imports_nothing_of_the_runner():
    """Analysis reports progress through `cylsweep.progress`, never the runner's modules."""
    into_run = sorted(
        f"{name} -> {module}"
        for name, path in MODULES.items()
        if name.startswith("cylsweep.analysis")
        for module, _ in _imports(path, top_level_only=False)
        if module == "cylsweep.run" or module.startswith("cylsweep.run.")
    )
    assert into_run == []


def _rich_progress_imports(path: Path) -> bool:
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module == "rich.progress":
            return True
        if isinstance(node, ast.Import) and any(a.name == "rich.progress" for a in node.names):
            return True
    return False


def test_only_the_faces_draw_progress_with_rich():
    """rich's progress displays are made at the faces (`cli`, `faces`) only; the layers below
    tell a `cylsweep.progress.ProgressMeter`."""
    drawing = sorted(name for name, path in MODULES.items() if _rich_progress_imports(path))
    assert drawing, "the terminal bar is drawn with rich.progress somewhere"
    outside = [n for n in drawing if n.split(".")[1] not in {"cli", "faces"}]
    assert outside == []


def test_the_progress_protocol_imports_only_the_standard_library():
    tree = ast.parse(MODULES["cylsweep.progress"].read_text())
    names = {
        node.module if isinstance(node, ast.ImportFrom) else alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.Import | ast.ImportFrom)
        for alias in node.names
    }
    names.discard("__future__")
    assert {n.split(".")[0] for n in names} <= {
        "contextlib",
        "contextvars",
        "time",
        "collections",
        "dataclasses",
    }


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_is_imported_from_another_module(name):
    private = [
        f"{module}.{n}"
        for module, names in _imports(MODULES[name], top_level_only=False)
        for n in names
        if n.startswith("_") and not n.endswith("__") and module != name
    ]
    assert private == []


def test_a_tiles_typed_results_are_the_result_files_tile_variables_by_name():
    from dataclasses import fields

    from cylsweep.plan.records import TileData, TileStats
    from cylsweep.store.layout import TILE_STATS_VARIABLES, TILE_VARIABLES, stats_field

    assert sorted(f.name for f in fields(TileData)) == sorted(v.name for v in TILE_VARIABLES)
    assert [f.name for f in fields(TileStats)] == [stats_field(v) for v in TILE_STATS_VARIABLES]


def test_every_status_mapping_derives_from_the_one_table():
    import diffrax
    import jax.numpy as jnp
    import numpy as np

    from cylsweep.model.domain import BOUNDARIES
    from cylsweep.solve.status import Ending, Status, ending_of, status_of

    results = [
        diffrax.RESULTS.successful,
        diffrax.RESULTS.event_occurred,
        diffrax.RESULTS.dt_min_reached,
        diffrax.RESULTS.max_steps_reached,
    ]
    assert [int(ending_of(r)) for r in results] == [
        Ending.COMPLETED,
        Ending.EVENT,
        Ending.STALLED,
        Ending.MAX_STEPS,
    ]
    endings = np.array([Ending.COMPLETED, Ending.STALLED, Ending.MAX_STEPS, Ending.FAILURE])
    host = status_of(endings, np.zeros(4, dtype=int))
    assert host.tolist() == [
        Status.COMPLETED,
        Status.STALLED,
        Status.MAX_STEPS,
        Status.SOLVER_FAILURE,
    ]
    # An event's status names the boundary, on the host and in a kernel alike.
    boundary = np.arange(len(BOUNDARIES))
    event = np.full(len(BOUNDARIES), int(Ending.EVENT))
    on_host = status_of(event, boundary)
    in_kernel = np.asarray(status_of(jnp.asarray(event), jnp.asarray(boundary)))
    assert on_host.tolist() == in_kernel.tolist()
    assert [Status(int(s)).label for s in on_host] == [f"left_domain_{b}" for b in BOUNDARIES]


@pytest.mark.parametrize(
    ("lower", "upper"),
    [("store", "engine"), ("analysis", "run")],
    ids=["the file format does not depend on the solver", "the analysis not on the runner"],
)
def test_the_two_arrows_that_once_pointed_up_are_gone(lower, upper):
    """The result file's format (store) below the solver (engine); the analysis beside, not
    above, the runner: no import of `upper` from `lower`, not even one inside a function."""
    offending = [
        f"{name} imports {module}"
        for name in MODULES
        if name.startswith(f"cylsweep.{lower}.") or name == f"cylsweep.{lower}"
        for module, _ in _imports(MODULES[name], top_level_only=False)
        if module == f"cylsweep.{upper}" or module.startswith(f"cylsweep.{upper}.")
    ]
    assert offending == []


@pytest.mark.parametrize(
    ("source", "under", "expected"),
    [
        ("quick.h5", None, "results/quick"),
        ("runs/paper.h5.partial", None, "results/paper"),
        ("run.v2.h5", None, "results/run.v2"),
        ("data/trace.csv.gz", "experiment", "results/experiment/trace"),
    ],
)
def test_one_default_output_directory_for_every_command(source, under, expected):
    from cylsweep.plumbing.outputs import default_output_dir

    assert default_output_dir(source, under=under).as_posix() == expected
    named = [
        name
        for name, path in MODULES.items()
        if "def default_output_dir" in path.read_text() and name != "cylsweep.plumbing.outputs"
    ]
    assert named == []
