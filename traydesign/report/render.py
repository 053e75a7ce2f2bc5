"""One document model, two renderers: a self-contained HTML page and a Markdown README.

The report is built once as a list of blocks (:class:`Heading`, :class:`Para`, :class:`Table`,
:class:`Fig`, :class:`Note`, :class:`Pre`); :func:`to_html` embeds every figure as a base64 PNG
(no network needed to view the page) and :func:`to_markdown` links the files in ``figures/``, so
both carry the same content.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from typing import Sequence, Union

from .figures import RenderedFigure


@dataclass(frozen=True)
class Heading:
    level: int
    text: str
    anchor: str = ""


@dataclass(frozen=True)
class Para:
    text: str


@dataclass(frozen=True)
class Note:
    """A highlighted remark (a study not built, a quick build, a failed figure)."""

    text: str
    kind: str = "info"  # info | warn


@dataclass(frozen=True)
class Pre:
    text: str


@dataclass(frozen=True)
class Table:
    header: Sequence[str]
    rows: Sequence[Sequence[str]]
    cls: str = ""
    #: per-row CSS class (HTML only), e.g. "pass"/"fail"
    row_cls: Sequence[str] = field(default_factory=tuple)
    caption: str = ""


@dataclass(frozen=True)
class Bullets:
    """A list of short paragraphs (the reasons a claim does not hold)."""

    items: Sequence[str]


@dataclass(frozen=True)
class Fig:
    fig: RenderedFigure
    number: int


Block = Union[Heading, Para, Note, Pre, Table, Fig, Bullets]

#: width of the page's column (CSS px): no table or figure is wider
COLUMN_PX = 1100
#: estimated CSS px per character of table text (0.92 em of a 16 px sans-serif font, generous)
_CHAR_PX = 8.0
#: horizontal padding and border of one cell (CSS px)
_CELL_PAD_PX = 20.0


def _col_px(header: str, cells: Sequence[str]) -> float:
    """Estimated width of one column: a header wraps between words, a number never, text at 28 characters."""
    widest = max((len(w) for w in header.split()), default=1)
    for c in cells:
        widest = max(widest, len(c) if _looks_numeric(c) else min(len(c), 28, max((len(w) for w in c.split()),
                                                                                  default=0) + 12))
    return widest * _CHAR_PX + _CELL_PAD_PX


def split_wide(t: Table, width_px: float = COLUMN_PX) -> list[Table]:
    """``t`` as one or more tables that each fit ``width_px``: the leading text columns (the row's
    name) are repeated in every part and the other columns are dealt out in order."""
    cols = list(zip(*t.rows)) if t.rows else [()] * len(t.header)
    widths = [_col_px(h, c) for h, c in zip(t.header, cols)]
    if sum(widths) <= width_px or len(t.header) < 3:
        return [t]
    keys = 0  # the row's name: leading columns of short words
    while keys < len(t.header) - 1 and not any(_looks_numeric(c) or len(c) > 16 for c in cols[keys]):
        keys += 1
    keys = max(1, min(keys, len(t.header) - 2))
    room = width_px - sum(widths[:keys])
    parts, cur, used = [], [], 0.0
    for j in range(keys, len(t.header)):
        if cur and used + widths[j] > room:
            parts.append(cur)
            cur, used = [], 0.0
        cur.append(j)
        used += widths[j]
    parts.append(cur)
    if len(parts) == 1:
        return [t]
    out = []
    for k, part in enumerate(parts):
        idx = list(range(keys)) + part
        cap = (t.caption + " " if t.caption else "") + f"(part {k + 1} of {len(parts)})"
        out.append(Table([t.header[i] for i in idx], [[row[i] for i in idx] for row in t.rows], t.cls, t.row_cls,
                         cap))
    return out

CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#111;line-height:1.45}
h1{font-size:1.7em;margin-bottom:.2em}h2{margin-top:2em;border-bottom:1px solid #ccc;padding-bottom:.2em}
h3{margin-top:1.4em}
.table-wrap{max-width:100%;overflow-x:auto;margin:.8em 0}
table{border-collapse:collapse;font-size:.92em}
caption{text-align:left;font-style:italic;padding-bottom:.3em}
th,td{border:1px solid #bbb;padding:.3em .55em;text-align:left;vertical-align:top}
th{background:#eef1f5}tr.pass td.holds{background:#dff3e3;font-weight:bold}
tr.fail td.holds{background:#fbe0dc;font-weight:bold}tr.unknown td.holds{background:#f1f1f1}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
code{overflow-wrap:anywhere}.nw{white-space:nowrap}p,li,td{overflow-wrap:break-word}
figure{margin:1.2em 0;page-break-inside:avoid;break-inside:avoid}
figure img{max-width:100%;height:auto;border:1px solid #ddd;box-sizing:border-box}
ul.why li{margin:.35em 0}
figcaption{font-size:.92em;color:#333;margin-top:.3em}
.note{border-left:4px solid #0072B2;background:#eef5fb;padding:.5em .8em;margin:.8em 0}
.note.warn{border-left-color:#D55E00;background:#fdf0e8}
pre{background:#f6f8fa;padding:.6em;overflow-x:auto;font-size:.85em}
nav ol{columns:2}
@media print{body{max-width:none;margin:0}nav{display:none}h2{page-break-after:avoid}}
"""


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def anchor(h: Heading) -> str:
    return h.anchor or _slug(h.text)


# --------------------------------------------------------------------------- HTML
def _inline(text: str) -> str:
    """Escape, then turn `code` into <code> and **bold** into <b> (the Markdown subset we use)."""
    esc = html.escape(text, quote=False)
    esc = re.sub(r"`([^`]+)`", r"<code>\1</code>", esc)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", esc)


_HYPHENATED = re.compile(r"(?<![\w.+-])[\w.+]+(?:-[\w.+]+)+(?![\w.+-])")


def _cell(text: str) -> str:
    """A table cell's HTML: hyphenated names (``length-20pct-1m``, ``ruckig-zvd+lqr``) never break
    at their hyphens; a narrow column wraps between words instead."""
    return _HYPHENATED.sub(lambda m: f'<span class="nw">{m.group(0)}</span>', _inline(text))


def _html_table(t: Table) -> str:
    cls = f' class="{t.cls}"' if t.cls else ""
    # the box scrolls sideways when a table is wider than the page; the page itself never does
    out = [f'<div class="table-wrap"><table{cls}>']
    if t.caption:
        out.append(f"<caption>{_inline(t.caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{_cell(h)}</th>" for h in t.header) + "</tr></thead><tbody>")
    for i, row in enumerate(t.rows):
        rc = t.row_cls[i] if i < len(t.row_cls) and t.row_cls[i] else ""
        out.append(f'<tr class="{rc}">' if rc else "<tr>")
        for h, c in zip(t.header, row):
            tdc = "holds" if h.lower().startswith("holds") else ("num" if _looks_numeric(c) else "")
            out.append(f'<td class="{tdc}">{_cell(c)}</td>' if tdc else f"<td>{_cell(c)}</td>")
        out.append("</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def _looks_numeric(c: str) -> bool:
    """A number as :mod:`.numbers` prints it, with an optional unit (right-aligned, never wrapped)."""
    return c.strip() == "–" or bool(re.fullmatch(r"([<>] )?[+\-−]?[0-9.]+(e[+\-]?[0-9]+|×10[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+)?( ?[a-zA-Zµ°/²%]+)?",
                             c.strip()))


def to_html(title: str, blocks: Sequence[Block]) -> str:
    """The whole page; figures as ``data:image/png;base64`` so the file stands alone."""
    toc = [b for b in blocks if isinstance(b, Heading) and b.level == 2]
    body = []
    for b in blocks:
        if isinstance(b, Heading):
            body.append(f'<h{b.level} id="{anchor(b)}">{_inline(b.text)}</h{b.level}>')
            if b.level == 1 and toc:
                items = "".join(f'<li><a href="#{anchor(h)}">{_inline(h.text)}</a></li>' for h in toc)
                body.append(f"<nav><ol>{items}</ol></nav>")
        elif isinstance(b, Para):
            body.append(f"<p>{_inline(b.text)}</p>")
        elif isinstance(b, Note):
            body.append(f'<div class="note {b.kind}">{_inline(b.text)}</div>')
        elif isinstance(b, Pre):
            body.append(f"<pre>{html.escape(b.text)}</pre>")
        elif isinstance(b, Table):
            body.extend(_html_table(p) for p in split_wide(b))
        elif isinstance(b, Bullets):
            body.append('<ul class="why">' + "".join(f"<li>{_inline(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Fig):
            f = b.fig
            data = base64.b64encode(f.png).decode("ascii")
            body.append(f'<figure id="fig-{f.stem}"><img alt="{html.escape(f.title)}" '
                        f'src="data:image/png;base64,{data}">'
                        f"<figcaption><b>Figure {b.number}: {_inline(f.title)}.</b> {_inline(f.caption)}"
                        f"</figcaption></figure>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


# --------------------------------------------------------------------------- Markdown
def _md_cell(c: str) -> str:
    return c.replace("|", "\\|").replace("\n", " ")


def to_markdown(blocks: Sequence[Block]) -> str:
    """GitHub-flavoured Markdown; figures as ``figures/<stem>.png`` with a link to the SVG."""
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append("#" * b.level + " " + b.text)
        elif isinstance(b, Para):
            out.append(b.text)
        elif isinstance(b, Note):
            out.append("> " + ("**Note:** " if b.kind == "info" else "**Warning:** ") + b.text)
        elif isinstance(b, Pre):
            out.append("```\n" + b.text.rstrip("\n") + "\n```")
        elif isinstance(b, Bullets):
            out.append("\n".join(f"- {i}" for i in b.items))
        elif isinstance(b, Table):
            lines = []
            if b.caption:
                lines.append(f"*{b.caption}*\n")
            lines.append("| " + " | ".join(_md_cell(h) for h in b.header) + " |")
            lines.append("|" + "|".join("---" for _ in b.header) + "|")
            for row in b.rows:
                lines.append("| " + " | ".join(_md_cell(c) for c in row) + " |")
            out.append("\n".join(lines))
        elif isinstance(b, Fig):
            f = b.fig
            out.append(f"![{f.title}](figures/{f.stem}.png)\n\n**Figure {b.number}: {f.title}.** {f.caption} "
                       f"([SVG](figures/{f.stem}.svg))")
    return "\n\n".join(out) + "\n"
