"""The report as one self-contained HTML page (``report.html`` beside ``report.md``).

Everything is inside the file: the figures (PNG) and the flight animation (GIF) as base64
``data:`` URIs, the style sheet in a ``<style>`` element, the metrics as HTML tables. It loads
nothing from anywhere and runs no script, so it can be mailed or archived alone and opens the
same in any browser. Like ``report.md`` it holds no dates, so a rerun writes the same bytes.

The page says what ``report.md`` says: both are rendered from the blocks of
:mod:`quadcosim.results.report` (:mod:`quadcosim.results.report_blocks`).
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from pathlib import Path

from quadcosim.results import report_blocks as R


_MIME = {".png": "image/png", ".gif": "image/gif"}

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; max-width: 60rem;
       margin: 2rem auto; padding: 0 1rem; color: #222; line-height: 1.45; }
h1 { border-bottom: 2px solid #ddd; padding-bottom: .3rem; }
h2 { border-bottom: 1px solid #eee; padding-bottom: .2rem; margin-top: 2rem; }
code { background: #f3f3f3; padding: 0 .25rem; border-radius: 3px; }
.notice { border-left: 4px solid #d9822b; background: #fff5e6; padding: .5rem 1rem; }
table { border-collapse: collapse; margin: .5rem 0 1rem; font-size: .9rem; }
th, td { border: 1px solid #ccc; padding: .2rem .5rem; }
th { background: #f5f5f5; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1rem 0 2rem; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-weight: 600; margin-bottom: .3rem; }
.missing { color: #a33; }
""".strip()


def _inline(text: str) -> str:
    """Escaped ``text`` with its ```code``` and ``**bold**`` marks as HTML."""
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


def data_uri(path: Path) -> str:
    """The file at ``path`` as a base64 ``data:`` URI (PNG or GIF)."""
    mime = _MIME.get(path.suffix.lower())
    if mime is None:
        raise ValueError(f"{path}: only {', '.join(_MIME)} images are embedded")
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _cell(x: object, tag: str) -> str:
    num = isinstance(x, (int, float)) and not isinstance(x, bool)
    cls = ' class="num"' if num and tag == "td" else ""
    return f"<{tag}{cls}>{_inline(R.format_cell(x))}</{tag}>"


def _table(t: R.Table) -> str:
    head = "".join(_cell(h, "th") for h in t.header)
    body = "\n".join("<tr>" + "".join(_cell(c, "td") for c in row) + "</tr>" for row in t.rows)
    return f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>"


def _picture(p: R.Picture, base: Path) -> str:
    paper = f" (paper fig. {html.escape(p.paper)})" if p.paper else ""
    caption = f"<figcaption>{_inline(p.caption)}{paper}</figcaption>"
    src = base / p.src
    if not src.is_file():
        return f'<figure>{caption}<p class="missing">{html.escape(p.src)} is missing</p></figure>'
    alt = html.escape(p.caption)
    return f'<figure>{caption}<img src="{data_uri(src)}" alt="{alt}"></figure>'


def to_html(blocks: Sequence[R.Block], base: str | Path, title: str) -> str:
    """The blocks as a complete HTML page; pictures are read from ``base`` (the report's folder)
    and embedded."""
    base = Path(base)
    parts: list[str] = []
    for b in blocks:
        if isinstance(b, R.Heading):
            parts.append(f"<h{b.level}>{_inline(b.text)}</h{b.level}>")
        elif isinstance(b, R.Paragraph):
            parts.append(f"<p>{_inline(b.text)}</p>")
        elif isinstance(b, R.Notice):
            parts.append(f'<p class="notice">{_inline(b.text)}</p>')
        elif isinstance(b, R.Bullets):
            parts.append("<ul>\n" + "\n".join(f"<li>{_inline(i)}</li>" for i in b.items) + "\n</ul>")
        elif isinstance(b, R.Table):
            parts.append(_table(b))
        elif isinstance(b, R.Picture):
            parts.append(_picture(b, base))
        else:
            raise TypeError(f"not a report block: {b!r}")
    body = "\n".join(parts)
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{html.escape(title)}</title>\n<style>\n{_STYLE}\n</style>\n</head>\n<body>\n{body}\n</body>\n</html>\n")


def write_html(blocks: Sequence[R.Block], out_path: str | Path, title: str) -> Path:
    """Write the blocks as a self-contained page to ``out_path`` (pictures relative to its folder)."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(to_html(blocks, out_path.parent, title), encoding="utf-8")
    return out_path
