"""The report's page model (text, tables, figures, collapsible details and
sections), the guarded figure builder, and its two renderings: one
self-contained HTML page and a Markdown summary."""

from __future__ import annotations

import base64
import html as _html
import re
from dataclasses import dataclass, field

from .. import figures as figs

# --------------------------------------------------------------------------
# the report's content, independent of its two renderings
# --------------------------------------------------------------------------

@dataclass
class _Text:
    text: str


@dataclass
class _Table:
    header: list[str]
    rows: list[list[str]]
    caption: str = ""
    status_col: int | None = None
    highlight: set[int] = field(default_factory=set)


@dataclass
class _Fig:
    slug: str
    caption: str
    png: bytes
    wide: bool = False
    number: int = 0
    file: str = ""


@dataclass
class _Details:
    summary: str
    blocks: list


@dataclass
class _Section:
    anchor: str
    title: str
    blocks: list


# --------------------------------------------------------------------------
# figures, guarded: a figure that cannot be drawn becomes a note, not a crash
# --------------------------------------------------------------------------

class _Builder:
    def __init__(self) -> None:
        self.notes: list[str] = []

    def figure(self, slug: str, caption: str, draw, wide: bool = False) -> _Fig | None:
        try:
            fig = draw()
            png = figs.to_png(fig)
        except Exception as exc:  # a figure must not take the whole report down
            self.notes.append(f"figure '{slug}' could not be drawn: "
                              f"{type(exc).__name__}: {' '.join(str(exc).split())}")
            return None
        return _Fig(slug=slug, caption=caption, png=png, wide=wide)



# --------------------------------------------------------------------------
# rendering
# --------------------------------------------------------------------------

_CSS = """
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"Helvetica Neue",Arial,sans-serif;
margin:0;color:#1d2330;background:#f4f6f9;line-height:1.45;font-size:15px}
header{background:#1f3a5f;color:#fff;padding:18px 28px 14px}
header h1{margin:0;font-size:1.45em;font-weight:600}
header p{margin:4px 0 0;opacity:.85;font-size:.88em}
nav{background:#fff;border-bottom:1px solid #dde1e7;padding:7px 28px}
nav a{margin-right:16px;color:#1f3a5f;text-decoration:none;font-size:.9em;white-space:nowrap}
nav a:hover{text-decoration:underline}
main{max-width:1320px;margin:0 auto;padding:6px 24px 40px}
section{background:#fff;border:1px solid #dde1e7;border-radius:6px;padding:4px 20px 14px;
margin:16px 0}
h2{font-size:1.18em;border-bottom:2px solid #e4e8ee;padding-bottom:5px;margin:12px 0 10px}
p{margin:6px 0 10px}
.figs{display:grid;grid-template-columns:repeat(auto-fit,minmax(560px,1fr));gap:14px;
margin:10px 0}
figure{margin:0;border:1px solid #e4e8ee;border-radius:4px;padding:6px;background:#fff}
figure.wide{grid-column:1/-1}
figure img{display:block;max-width:100%;height:auto;margin:0 auto}
figcaption{font-size:.82em;color:#4a5263;margin-top:4px}
.scroll{overflow-x:auto;margin:8px 0 12px}
table{border-collapse:collapse;font-size:.8em}
caption{text-align:left;font-weight:600;font-size:1.05em;padding:4px 0;color:#2b3445}
th,td{border:1px solid #dde1e7;padding:3px 7px;text-align:left;white-space:nowrap;
vertical-align:top}
td.num{text-align:right;font-variant-numeric:tabular-nums}
td.wrap{white-space:normal;overflow-wrap:anywhere;min-width:220px;max-width:640px}
thead th{background:#eef1f5;position:sticky;top:0}
tbody tr:nth-child(even){background:#fafbfc}
tr.diff td{background:#fff4d6}
.badge{display:inline-block;padding:0 8px;border-radius:9px;font-size:.9em;font-weight:600;
background:#e8ebf0;color:#3a4252}
.badge.ok,.badge.pass{background:#d9f2e1;color:#17652f}
.badge.diverged,.badge.warn{background:#fde6c8;color:#8a4b00}
.badge.failed,.badge.fail,.badge.regression{background:#fad4d4;color:#8d1b1b}
details{margin:8px 0}
details summary{cursor:pointer;font-weight:600;color:#1f3a5f}
footer{color:#6a7282;font-size:.8em;text-align:center;padding:10px}
"""

_NUMERIC = re.compile(r"^[−+-]?(\d[\d,]*\.?\d*|\.\d+)([eE][−+-]?\d+)?( ?[a-zµ]*s)?$|^[–∞]$")


def _badge(status: str) -> str:
    s = status.strip().lower()
    if any(w in s for w in ("fail", "regress", "error")):
        cls = "failed"
    elif "diverg" in s or "warn" in s:
        cls = "diverged"
    elif re.search(r"\b(ok|pass|passed|accepted)\b", s):
        cls = "ok"
    else:
        cls = ""
    return f'<span class="badge {cls}">{_html.escape(status)}</span>'


def _html_table(t: _Table) -> str:
    out = ['<div class="scroll"><table>']
    if t.caption:
        out.append(f"<caption>{_html.escape(t.caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{_html.escape(h)}</th>" for h in t.header)
               + "</tr></thead><tbody>")
    for i, row in enumerate(t.rows):
        cells = []
        for j, c in enumerate(row):
            if t.status_col is not None and j == t.status_col and c not in ("–", ""):
                cells.append(f"<td>{_badge(c)}</td>")
                continue
            cls = "num" if _NUMERIC.match(c) else ("wrap" if len(c) > 60 else "")
            cells.append(f'<td class="{cls}">{_html.escape(c)}</td>' if cls
                         else f"<td>{_html.escape(c)}</td>")
        tr = '<tr class="diff">' if i in t.highlight else "<tr>"
        out.append(tr + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def _html_blocks(blocks: list) -> str:
    out = []
    pending: list[_Fig] = []

    def flush():
        if pending:
            out.append('<div class="figs">' + "".join(
                f'<figure class="{"wide" if f.wide else ""}"><img alt="Figure {f.number}: '
                f'{_html.escape(f.caption, quote=True)}" src="data:image/png;base64,'
                f'{base64.b64encode(f.png).decode("ascii")}"><figcaption><b>Figure {f.number}.'
                f"</b> {_html.escape(f.caption)}</figcaption></figure>" for f in pending)
                + "</div>")
            pending.clear()

    for blk in blocks:
        if isinstance(blk, _Fig):
            pending.append(blk)
            continue
        flush()
        if isinstance(blk, _Text):
            out.append(f"<p>{_html.escape(blk.text)}</p>")
        elif isinstance(blk, _Table):
            out.append(_html_table(blk))
        elif isinstance(blk, _Details):
            out.append(f"<details><summary>{_html.escape(blk.summary)}</summary>"
                       f"{_html_blocks(blk.blocks)}</details>")
    flush()
    return "".join(out)


def _render_html(title: str, subtitle: str, sections: list[_Section]) -> str:
    nav = "".join(f'<a href="#{s.anchor}">{_html.escape(s.title)}</a>' for s in sections)
    body = "".join(f'<section id="{s.anchor}"><h2>{_html.escape(s.title)}</h2>'
                   f"{_html_blocks(s.blocks)}</section>" for s in sections)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{_html.escape(title)}</title><style>{_CSS}</style></head><body>"
            f"<header><h1>{_html.escape(title)}</h1><p>{_html.escape(subtitle)}</p></header>"
            f"<nav>{nav}</nav><main>{body}</main>"
            "<footer>Generated by sph-harness report. Self-contained page: figures are "
            "embedded, no external resources.</footer></body></html>\n")


def _md_cell(c: str) -> str:
    return c.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _md_table(t: _Table) -> str:
    lines = []
    if t.caption:
        lines.append(f"**{_md_cell(t.caption)}**\n")
    lines.append("| " + " | ".join(_md_cell(h) for h in t.header) + " |")
    lines.append("|" + "|".join("---" for _ in t.header) + "|")
    for i, row in enumerate(t.rows):
        cells = [_md_cell(c) for c in row]
        if i in t.highlight and cells:
            cells[0] = f"**{cells[0]}**"
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _md_blocks(blocks: list, level: int = 3) -> str:
    out = []
    for blk in blocks:
        if isinstance(blk, _Text):
            out.append(blk.text + "\n")
        elif isinstance(blk, _Table):
            out.append(_md_table(blk))
        elif isinstance(blk, _Fig):
            out.append(f"![Figure {blk.number}]({blk.file})\n\n*Figure {blk.number}.* "
                       f"{blk.caption}\n")
        elif isinstance(blk, _Details):
            out.append(f"{'#' * level} {blk.summary}\n")
            out.append(_md_blocks(blk.blocks, level + 1))
    return "\n".join(out)


def _render_md(title: str, subtitle: str, sections: list[_Section]) -> str:
    parts = [f"# {title}\n", f"{subtitle}\n",
             "Contents: " + ", ".join(f"[{s.title}](#{s.anchor})" for s in sections) + "\n"]
    for s in sections:
        parts.append(f'<a id="{s.anchor}"></a>\n\n## {s.title}\n')
        parts.append(_md_blocks(s.blocks))
    return "\n".join(parts)
