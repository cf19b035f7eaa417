"""The example notebook runs from top to bottom in a fresh kernel, as a new user runs it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "quickstart.ipynb"


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    work = tmp_path_factory.mktemp("notebook")
    path = work / NOTEBOOK.name
    shutil.copy(NOTEBOOK, path)
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(work)}}
    )
    client.execute()
    return nb, work


def _outputs(nb, kind):
    return [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs if kind(o)]


def test_the_notebook_runs_without_an_error_and_writes_its_sweep(executed):
    nb, work = executed
    assert not _outputs(nb, lambda o: o.output_type == "error")
    assert (work / "notebook_sweep.h5").is_file()


def test_the_sweep_cell_shows_a_dataset_and_the_progress_line(executed):
    nb, _ = executed
    sweep_cell = next(c for c in nb.cells if "cs.sweep(" in c.source)
    texts = [o.get("data", {}).get("text/plain", "") for o in sweep_cell.outputs]
    assert any("xarray.Dataset" in t for t in texts)
    assert any(t.startswith("sweep: 36/36 points (100 %)") for t in texts)


def test_the_map_and_the_responses_render_as_images_once_each(executed):
    nb, _ = executed
    for marker in ("cs.fit_map(", "cs.show("):
        cell = next(c for c in nb.cells if marker in c.source)
        images = [o for o in cell.outputs if "image/png" in o.get("data", {})]
        assert len(images) == 1, marker  # returned, not also drawn through pyplot


def test_the_numbers_printed_come_from_the_file(executed):
    import cylsweep as cs

    nb, work = executed
    cell = next(c for c in nb.cells if "worst FIT" in c.source)
    printed = "".join(o.get("text", "") for o in cell.outputs if o.output_type == "stream")
    ds = cs.open(work / "notebook_sweep.h5", trajectories=False)
    worst = float(ds.fit.min("channel").min())
    assert f"worst FIT (min over channels): {worst:.2f} %" in printed
