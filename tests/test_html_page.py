"""The self-contained HTML page builder: escaping, no external resources, atomic write, and a
real render in headless Chromium (screenshot not blank, no console messages)."""

import base64
import io
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from browser import chromium_path, is_blank, render
from cylsweep.analysis.html import CSP, Page, format_number

NASTY = """<script>alert(1)</script> & "double" 'single'"""
ESCAPED_SCRIPT = "&lt;script&gt;alert(1)&lt;/script&gt;"
ESCAPED_NASTY = "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &quot;double&quot; &#x27;single&#x27;"

requires_chromium = pytest.mark.skipif(
    chromium_path() is None,
    reason="Chromium not found (apt-get install chromium; .ci/run installs it)",
)


def small_png() -> bytes:
    fig = Figure(figsize=(3, 2), dpi=80)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    x = np.linspace(0.0, 2.0 * np.pi, 50)
    ax.plot(x, np.sin(x), color="tab:blue")
    ax.set_title("sin")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def small_svg() -> bytes:
    fig = Figure(figsize=(2.5, 1.8), layout="tight")
    FigureCanvasAgg(fig)
    fig.subplots().plot([0, 1, 2], [0, 1, 0])
    buf = io.BytesIO()
    fig.savefig(buf, format="svg")
    return buf.getvalue()


def nasty_page() -> Page:
    page = Page(NASTY)
    page.heading(NASTY)
    page.heading(NASTY, level=3)
    page.paragraph(NASTY)
    page.table([NASTY, "value"], [[NASTY, 1.5], ["x", float("nan")]], caption=NASTY)
    page.image(small_png(), alt=NASTY, caption=NASTY)
    page.svg_image(small_svg(), alt=NASTY, caption=NASTY)
    page.preformatted(NASTY)
    page.definition_list([(NASTY, NASTY), ("n", 3)])
    return page


def test_all_text_is_escaped():
    doc = nasty_page().render()
    assert ESCAPED_SCRIPT in doc
    assert "<script" not in doc.lower()
    assert "alert(1)</script>" not in doc
    # title (in <title> and the header), 2 headings, paragraph, header cell, body cell,
    # 3 captions, 2 alts, pre, dt, dd
    assert doc.count(ESCAPED_NASTY) == 15
    assert f"<title>{ESCAPED_NASTY}</title>" in doc
    assert f"<pre>{ESCAPED_NASTY}</pre>" in doc
    assert f'alt="{ESCAPED_NASTY}"' in doc
    # no raw quote or ampersand from the text survives
    assert '"double"' not in doc
    assert "'single'" not in doc
    assert " & " not in doc


def test_document_head():
    doc = Page("t").render()
    assert doc.startswith("<!DOCTYPE html>")
    assert '<meta charset="utf-8">' in doc
    assert '<meta name="viewport"' in doc
    m = re.search(r'<meta http-equiv="Content-Security-Policy" content="([^"]*)">', doc)
    assert m is not None
    assert m.group(1).replace("&#x27;", "'") == CSP
    assert CSP == "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
    assert "<style>" in doc
    assert "max-width: 100%" in doc


def test_no_external_resources_and_images_are_data_uris():
    png, svg = small_png(), small_svg()
    page = nasty_page()
    page.image(png, alt="png")
    page.svg_image(svg, alt="svg")
    doc = page.render()
    lower = doc.lower()
    for bad in ("http://", "https://", "ftp://", 'src="/', "src='/", "href=", "url(", "@import"):
        assert bad not in lower, bad
    assert "<svg" not in lower  # SVG is never inlined
    assert "<link" not in lower
    srcs = re.findall(r'<img src="([^"]*)"', doc)
    assert len(srcs) == 4
    assert len(re.findall(r"\bsrc=", doc)) == 4
    for src in srcs:
        assert src.startswith(("data:image/png;base64,", "data:image/svg+xml;base64,")), src[:40]
    decoded = {base64.b64decode(s.split(",", 1)[1]) for s in srcs}
    assert png in decoded
    assert svg in decoded


def test_format_number():
    assert format_number(1.23456789) == "1.235"
    assert format_number(np.float64(12345.678)) == "1.235e+04"
    assert format_number(float("nan")) == "—"
    assert format_number(np.float32(math.nan)) == "—"
    assert format_number(3) == "3"
    assert format_number(np.int64(7)) == "7"
    assert format_number(True) == "True"
    assert format_number("a") == "a"
    page = Page("t")
    page.table(["x"], [[float("nan")], [0.5]])
    doc = page.render()
    assert '<td class="num">—</td>' in doc
    assert '<td class="num">0.5</td>' in doc


def test_heading_level_is_checked():
    with pytest.raises(ValueError):
        Page("t").heading("h", level=7)


def test_write_is_atomic_and_equals_render(tmp_path, monkeypatch):
    page = nasty_page()
    target = tmp_path / "report.html"
    target.write_text("old contents", encoding="utf-8")
    assert page.write(target) == target
    assert target.read_text(encoding="utf-8") == page.render()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.html"]

    # a failure while replacing leaves the old file and no temp file
    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        Page("other").write(target)
    assert target.read_text(encoding="utf-8") == page.render()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.html"]


@requires_chromium
def test_page_renders_in_chromium(tmp_path):
    page = Page("Sweep report")
    page.heading("Worst case")
    page.paragraph(NASTY)
    page.table(["case", "FIT", "margin"], [["a", 1.25e-3, 0.5], ["b", float("nan"), 2]])
    page.image(small_png(), alt="a sine", caption="Figure 1")
    page.svg_image(small_svg(), alt="an svg", caption="Figure 2")
    page.definition_list([("runs", 3)])
    page.preformatted("a: 1\nb: [2, 3]\n")
    html_file = page.write(tmp_path / "page.html")
    shot = tmp_path / "page.png"
    messages = render(html_file, shot)
    assert messages == []
    assert shot.stat().st_size > 0
    assert not is_blank(shot)


@requires_chromium
def test_console_errors_are_detected(tmp_path):
    broken = tmp_path / "broken.html"
    broken.write_text(
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>broken</title></head>"
        "<body><h1>broken</h1><script>console.error('boom');</script></body></html>",
        encoding="utf-8",
    )
    messages = render(broken, tmp_path / "broken.png", width=400, height=300)
    assert any('"boom"' in m for m in messages), messages


@requires_chromium
def test_csp_blocks_a_script_that_slipped_through(tmp_path):
    doc = Page("csp").render()
    leaked = doc.replace("</main>", "<script>console.error('leak');</script></main>")
    html_file = tmp_path / "leak.html"
    html_file.write_text(leaked, encoding="utf-8")
    messages = render(html_file, tmp_path / "leak.png", width=400, height=300)
    assert not any("leak'" in m or '"leak"' in m for m in messages), messages
    assert any("Content Security Policy" in m for m in messages), messages


def test_is_blank(tmp_path):
    blank = tmp_path / "blank.png"
    busy = tmp_path / "busy.png"
    Path(blank).write_bytes(_png_of(np.full((40, 60, 3), 0.9)))
    img = np.full((40, 60, 3), 0.9)
    img[5:20, 5:30] = 0.1
    Path(busy).write_bytes(_png_of(img))
    assert is_blank(blank)
    assert not is_blank(busy)


def _png_of(rgb: np.ndarray) -> bytes:
    import matplotlib.image

    buf = io.BytesIO()
    matplotlib.image.imsave(buf, rgb, format="png")
    return buf.getvalue()
