"""A small, dependency-free builder of one self-contained HTML page.

Every piece of text is escaped; images are embedded as base64 data URIs; a
Content-Security-Policy forbids scripts and every external resource.
"""

from __future__ import annotations

import base64
import contextlib
import html
import math
import numbers
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

__all__ = ["CSP", "Page", "escape", "format_number"]

CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"

_STYLE = """\
body { font-family: system-ui, sans-serif; color: #1a1a1a; background: #f4f5f7;
       margin: 0; padding: 0 2rem 2rem; line-height: 1.45; }
header { background: #23395d; color: #ffffff; margin: 0 -2rem 1.5rem; padding: 1rem 2rem; }
header h1 { margin: 0; font-size: 1.6rem; }
main { max-width: 1100px; }
table { border-collapse: collapse; margin: 0.5rem 0 1.5rem; background: #ffffff; }
caption { caption-side: top; text-align: left; font-weight: 600; padding: 0.25rem 0; }
th, td { border: 1px solid #b8bec8; padding: 0.25rem 0.6rem; text-align: left; }
th { background: #dde3ec; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tbody tr:nth-child(even) { background: #f0f2f5; }
figure { margin: 0.5rem 0 1.5rem; }
figure img, img { max-width: 100%; height: auto; background: #ffffff; }
figcaption { font-size: 0.9rem; color: #444444; }
pre { background: #272c34; color: #e8e8e8; padding: 0.75rem 1rem; overflow-x: auto;
      border-radius: 4px; }
dl { display: grid; grid-template-columns: max-content auto; gap: 0.2rem 1rem; }
dt { font-weight: 600; }
dd { margin: 0; }
"""


def escape(x: object) -> str:
    """``html.escape(str(x), quote=True)``."""
    return html.escape(str(x), quote=True)


def format_number(x: object) -> str:
    """Text for a table cell: floats as ``.4g``, NaN as an em dash, anything else ``str``."""
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, numbers.Integral):
        return str(int(x))
    if isinstance(x, numbers.Real):
        v = float(x)
        if math.isnan(v):
            return "—"
        return f"{v:.4g}"
    return str(x)


def _is_number(x: object) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _data_uri(mime: str, data: bytes) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


class Page:
    """One HTML document, built block by block, rendered with :meth:`render`."""

    def __init__(self, title: str) -> None:
        self.title = str(title)
        self._blocks: list[str] = []

    def heading(self, text: str, level: int = 2) -> None:
        """A heading ``<h2>`` (level 1 to 6)."""
        if not 1 <= int(level) <= 6:
            raise ValueError(f"heading level must be 1..6, got {level!r}")
        n = int(level)
        self._blocks.append(f"<h{n}>{escape(text)}</h{n}>")

    def paragraph(self, text: str) -> None:
        """A paragraph of plain text."""
        self._blocks.append(f"<p>{escape(text)}</p>")

    def table(
        self,
        header: Sequence[str],
        rows: Sequence[Sequence[object]],
        caption: str | None = None,
    ) -> None:
        """A table; numbers go through :func:`format_number` and are right-aligned."""
        parts = ["<table>"]
        if caption is not None:
            parts.append(f"<caption>{escape(caption)}</caption>")
        parts.append("<thead><tr>" + "".join(f"<th>{escape(h)}</th>" for h in header))
        parts.append("</tr></thead><tbody>")
        for row in rows:
            cells = []
            for cell in row:
                if _is_number(cell):
                    cells.append(f'<td class="num">{escape(format_number(cell))}</td>')
                else:
                    cells.append(f"<td>{escape(format_number(cell))}</td>")
            parts.append("<tr>" + "".join(cells) + "</tr>")
        parts.append("</tbody></table>")
        self._blocks.append("\n".join(parts))

    def _figure(self, uri: str, alt: str, caption: str | None) -> None:
        img = f'<img src="{uri}" alt="{escape(alt)}">'
        cap = "" if caption is None else f"<figcaption>{escape(caption)}</figcaption>"
        self._blocks.append(f"<figure>{img}{cap}</figure>")

    def image(self, png: bytes, alt: str, caption: str | None = None) -> None:
        """A PNG image, embedded as a ``data:image/png`` URI."""
        self._figure(_data_uri("image/png", bytes(png)), alt, caption)

    def svg_image(self, svg: bytes, alt: str, caption: str | None = None) -> None:
        """An SVG image as a ``data:image/svg+xml`` URI in an ``<img>``, never inline."""
        self._figure(_data_uri("image/svg+xml", bytes(svg)), alt, caption)

    def preformatted(self, text: str) -> None:
        """A ``<pre>`` block, e.g. a YAML configuration."""
        self._blocks.append(f"<pre>{escape(text)}</pre>")

    def definition_list(self, items: Sequence[tuple[str, object]]) -> None:
        """Term/value pairs as a ``<dl>``; values go through :func:`format_number`."""
        body = "".join(f"<dt>{escape(k)}</dt><dd>{escape(format_number(v))}</dd>" for k, v in items)
        self._blocks.append(f"<dl>{body}</dl>")

    def render(self) -> str:
        """The whole document as a string."""
        title = escape(self.title)
        head = (
            "<!DOCTYPE html>\n"
            '<html lang="en">\n<head>\n'
            '<meta charset="utf-8">\n'
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f'<meta http-equiv="Content-Security-Policy" content="{escape(CSP)}">\n'
            f"<title>{title}</title>\n"
            f"<style>\n{_STYLE}</style>\n"
            "</head>\n"
        )
        body = "\n".join(self._blocks)
        return (
            f"{head}<body>\n<header><h1>{title}</h1></header>\n"
            f"<main>\n{body}\n</main>\n</body>\n</html>\n"
        )

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`render` to ``path`` atomically: a temp file beside it, then replace."""
        target = Path(path)
        text = self.render()
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)
            os.replace(tmp, target)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
        return target
