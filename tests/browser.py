"""Test helper: render an HTML file in headless Chromium, capture its console, judge screenshots.

Chromium started with ``--enable-logging=stderr --v=0`` writes every page console message
(``console.log``/``warn``/``error``, uncaught exceptions, Content-Security-Policy violations)
to stderr as a glog line, always at level INFO whatever the console level was::

    [19213:19213:1213/104552.814949:INFO:CONSOLE:3] "boom", source: file:///tmp/bad.html (3)

(older builds write ``INFO:CONSOLE(3)]``). A message with newlines continues on the
following lines, which carry no glog prefix.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import numpy as np

TIMEOUT_S = 60

# "[pid:tid:MMDD/HHMMSS.micro:LEVEL:file...]" - the prefix of every glog line.
_GLOG_PREFIX = re.compile(r"^\[\d+:\d+:\d{4}/\d{6}\.\d+:[A-Z]+:")
# The console marker: "...:INFO:CONSOLE:3] msg" or "...:INFO:CONSOLE(3)] msg".
_CONSOLE = re.compile(r"^\[[^\]]*:CONSOLE[:(][^\]]*\]\s?(?P<msg>.*)$")
# How a console message ends: '", source: file:///x.html (3)'.
_SOURCE_END = re.compile(r'", source: .* \(\d+\)$')


def chromium_path() -> str | None:
    """The Chromium executable, or None when none is installed."""
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    if os.access("/usr/bin/chromium", os.X_OK):
        return "/usr/bin/chromium"
    return None


def console_messages(stderr: str) -> list[str]:
    """The page console messages in a Chromium stderr log (multi-line ones joined back)."""
    messages: list[str] = []
    current: list[str] | None = None
    for line in stderr.splitlines():
        m = _CONSOLE.match(line)
        if m:
            if current is not None:
                messages.append("\n".join(current))
            current = [m.group("msg")]
        elif current is not None and not _GLOG_PREFIX.match(line):
            current.append(line)
        else:
            if current is not None:
                messages.append("\n".join(current))
            current = None
            continue
        if _SOURCE_END.search(current[-1]):
            messages.append("\n".join(current))
            current = None
    if current is not None:
        messages.append("\n".join(current))
    return messages


def render(html_file: Path, screenshot: Path, width: int = 1200, height: int = 1600) -> list[str]:
    """Screenshot ``html_file`` in headless Chromium; return the console messages it logged."""
    exe = chromium_path()
    if exe is None:
        raise RuntimeError("Chromium not found (install the Debian package 'chromium')")
    url = Path(html_file).resolve().as_uri()
    screenshot = Path(screenshot).resolve()
    with tempfile.TemporaryDirectory(prefix="chromium-profile-") as profile:
        cmd = [
            exe,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={profile}",
            "--enable-logging=stderr",
            "--v=0",
            f"--screenshot={screenshot}",
            f"--window-size={int(width)},{int(height)}",
            url,
        ]
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",
            start_new_session=True,  # its own process group: a timeout kills every child
        )
        try:
            out, err = proc.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            raise RuntimeError(f"Chromium did not finish within {TIMEOUT_S} s on {url}") from None
    if proc.returncode != 0 or not screenshot.is_file():
        raise RuntimeError(
            f"Chromium failed (exit {proc.returncode}) on {url}:\n{out}\n{err[-4000:]}"
        )
    return console_messages(err)


def is_blank(png: Path, tolerance: float = 1e-4) -> bool:
    """True when the image is (almost) one colour: at most ``tolerance`` of its pixels differ.

    A pixel differs when a channel is more than 8/255 away from the most common colour; a
    single short word on a 800x600 page is already about 0.1 % of the pixels.
    """
    import matplotlib.image

    img = np.asarray(matplotlib.image.imread(str(png)), dtype=float)
    if img.ndim == 2:
        img = img[..., None]
    rgb = np.round(img[..., :3] * 255).astype(np.int64).reshape(-1, min(img.shape[-1], 3))
    if rgb.shape[0] == 0:
        return True
    packed = np.zeros(rgb.shape[0], dtype=np.int64)
    for channel in range(rgb.shape[1]):
        packed = packed * 256 + rgb[:, channel]
    values, counts = np.unique(packed, return_counts=True)
    dominant = rgb[np.argmax(packed == values[np.argmax(counts)])]
    differing = np.any(np.abs(rgb - dominant) > 8, axis=1)
    return bool(differing.mean() <= tolerance)
