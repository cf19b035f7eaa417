"""The README's figures are not outputs (issue 24, item 5): they live where no command writes
by default, and scripts/readme_figures.sh makes them again.

The script is run here with a stand-in `cylsweep` (CYLSWEEP=...) in a copy of the repository's
layout, so the test checks what it copies and where, and what it leaves after a failure,
without a sweep; CI's users run it for real.
"""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

PNG = b"\x89PNG\r\n\x1a\n"
SCRIPT = Path("scripts/readme_figures.sh")


def readme_images(root: Path) -> list[str]:
    return re.findall(r"!\[[^\]]*\]\(([^)]+)\)", (root / "README.md").read_text())


def script_figures(root: Path) -> list[str]:
    line = re.search(r"^figures=\(([^)]*)\)", (root / SCRIPT).read_text(), re.M)
    assert line, "the script names its figures in one figures=(...) line"
    return line.group(1).split()


def test_the_readme_shows_the_figures_the_script_makes_from_outside_results(repo_root):
    images = readme_images(repo_root)
    quick = [i for i in images if i.startswith("docs/figures/quick/")]
    assert sorted(Path(i).name for i in quick) == sorted(script_figures(repo_root))
    for image in images:
        assert (repo_root / image).read_bytes().startswith(PNG), image
    # where the analysis commands write without -o (results/<file stem>/) holds none of them
    assert not any(i.startswith("results/quick/") for i in images)
    tracked = subprocess.run(
        ["git", "ls-files", "results/quick"], cwd=repo_root, capture_output=True, text=True
    )
    if tracked.returncode == 0:  # a git checkout: nothing of the quick job's output is kept
        assert tracked.stdout.strip() == ""


FAKE = """#!/usr/bin/env bash
# A stand-in cylsweep: `run JOB -o H5 -q`, then `fitmap|worst H5 -o OUT`.
set -e
echo "$*" >> "$CALLS"
case $1 in
  run) touch "$4" ;;
  fitmap) mkdir -p "$4"; printf '\\x89PNG\\r\\n\\x1a\\nmap' > "$4/fitmap_min_input1.png" ;;
  worst) [ -n "$FAIL_WORST" ] && exit 3
         printf '\\x89PNG\\r\\n\\x1a\\nworst' > "$4/worst_min_responses.png" ;;
esac
"""


@pytest.fixture
def layout(tmp_path, repo_root):
    """A copy of the script and configs/quick.yaml, old figures, and a stand-in cylsweep."""
    root = tmp_path / "repo"
    (root / "scripts").mkdir(parents=True)
    (root / "configs").mkdir()
    shutil.copy(repo_root / SCRIPT, root / SCRIPT)
    shutil.copy(repo_root / "configs" / "quick.yaml", root / "configs" / "quick.yaml")
    dest = root / "docs" / "figures" / "quick"
    dest.mkdir(parents=True)
    for name in script_figures(repo_root):
        (dest / name).write_bytes(PNG + b"old")
    fake = tmp_path / "cylsweep"
    fake.write_text(FAKE)
    fake.chmod(0o755)
    return root, fake, tmp_path / "calls"


def _run(root, fake, calls, **extra):
    env = {"PATH": "/usr/bin:/bin", "CYLSWEEP": str(fake), "CALLS": str(calls), **extra}
    env["TMPDIR"] = str(root.parent / "tmp")
    Path(env["TMPDIR"]).mkdir(exist_ok=True)
    return subprocess.run(["bash", str(root / SCRIPT)], env=env, capture_output=True, text=True)


def _files(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def test_the_script_replaces_only_the_readme_figures(layout):
    root, fake, calls = layout
    before = _files(root)
    done = _run(root, fake, calls)
    assert done.returncode == 0, done.stderr
    dest = root / "docs" / "figures" / "quick"
    assert (dest / "fitmap_min_input1.png").read_bytes() == PNG + b"map"
    assert (dest / "worst_min_responses.png").read_bytes() == PNG + b"worst"
    assert _files(root) == before  # nothing else written into the repository
    assert list((root.parent / "tmp").iterdir()) == []  # and its scratch removed
    commands = [line.split()[0] for line in calls.read_text().splitlines()]
    assert commands == ["run", "fitmap", "worst"]
    assert "configs/quick.yaml" in calls.read_text().splitlines()[0]


def test_a_failed_step_leaves_the_figures_as_they_were(layout):
    root, fake, calls = layout
    done = _run(root, fake, calls, FAIL_WORST="1")
    assert done.returncode != 0
    dest = root / "docs" / "figures" / "quick"
    assert {p.read_bytes() for p in dest.iterdir()} == {PNG + b"old"}
    assert list((root.parent / "tmp").iterdir()) == []
