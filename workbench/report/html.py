"""The one HTML writer of the project: the report (sections with figures, tables and pass/fail
badges) and the calibration report (a small markdown subset) share its page, style and escaping.

Every piece of text that reaches the page goes through :func:`esc`; file names in ``src``
attributes too. Nothing is fetched from the network (no scripts, fonts or style sheets), so the
page opens offline and a browser logs no errors.
"""

from __future__ import annotations

import html
import re
from collections.abc import Iterable, Sequence

from workbench.report.core import Check, SectionResult, Table

__all__ = ["CSS", "badge", "check_table", "document", "esc", "markdown_body", "markdown_page",
           "paragraphs", "section_html", "table_html"]

CSS = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;"
       "line-height:1.4;color:#222}"
       "table{border-collapse:collapse;margin:0.6em 0}"
       "td,th{border:1px solid #bbb;padding:3px 8px;font-size:90%;vertical-align:top}"
       "th{background:#eee;text-align:left}"
       "td.num{text-align:right;font-variant-numeric:tabular-nums}"
       "img{max-width:100%}figure{margin:1em 0}figcaption{font-size:90%;color:#444}"
       ".badge{display:inline-block;padding:1px 7px;border-radius:3px;font-size:85%;"
       "font-weight:bold;color:#fff}"
       ".pass{background:#2e7d32}.fail{background:#c62828}.none{background:#777}"
       ".purpose{font-style:italic}.note{background:#fff8e1;padding:4px 8px;"
       "border-left:3px solid #f9a825}"
       ".time{color:#666;font-size:85%}footer{margin-top:3em;font-size:85%;color:#555}"
       "section{border-top:1px solid #ddd;margin-top:2em}code{background:#f3f3f3}")


def esc(x: object) -> str:
    """``x`` as text, HTML-escaped (quotes too: safe inside attributes)."""
    return html.escape(str(x), quote=True)


def _inline(t: str) -> str:
    """Escaped text with ``code`` spans."""
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", esc(t))


def document(title: str, body: Iterable[str]) -> str:
    """A complete page: the shared style, ``title``, and the body's (already safe) HTML."""
    return "\n".join([f"<!doctype html><html lang='en'><head><meta charset='utf-8'>"
                      f"<title>{esc(title)}</title><style>{CSS}</style></head><body>",
                      *body, "</body></html>"])


_NUM = re.compile(r"^[-+]?[\d.,]+(e[-+]?\d+)?( ?(%|mm|deg|s|us|ms|um|m|GPa|1/m))?$")


def table_html(t: Table, cls: str = "") -> str:
    """A :class:`Table` (numbers right-aligned), its caption above it."""
    parts = [f"<table{f' class={esc(cls)!r}' if cls else ''}>"]
    if t.caption:
        parts.append(f"<caption style='caption-side:top;text-align:left'>{_inline(t.caption)}"
                     "</caption>")
    parts.append("<tr>" + "".join(f"<th>{_inline(h)}</th>" for h in t.header) + "</tr>")
    for row in t.rows:
        parts.append("<tr>" + "".join(
            f"<td class='num'>{esc(c)}</td>" if _NUM.match(str(c).strip()) else
            f"<td>{_inline(str(c))}</td>" for c in row) + "</tr>")
    parts.append("</table>")
    return "".join(parts)


def badge(passed: bool | None) -> str:
    """A PASS / FAIL badge (or "no checks")."""
    if passed is None:
        return "<span class='badge none'>no checks</span>"
    return ("<span class='badge pass'>PASS</span>" if passed
            else "<span class='badge fail'>FAIL</span>")


def fmt_value(v: float, unit: str) -> str:
    """A measured value rounded to 3 significant digits with its unit."""
    if v != v:  # NaN
        return "not measured"
    return f"{v:.3g} {unit}".strip()


def check_table(checks: Sequence[Check]) -> str:
    """The checks of a section: what, measured, the bound, why, and the badge."""
    rows = []
    for c in checks:
        rel = ">=" if c.at_least else "<="
        rows.append("<tr>" + "".join([
            f"<td>{_inline(c.name)}</td>",
            f"<td class='num'>{esc(fmt_value(c.value, c.unit))}</td>",
            f"<td class='num'>{esc(rel)} {esc(fmt_value(c.tolerance, c.unit))}</td>",
            f"<td>{_inline(c.why)}</td>",
            f"<td>{badge(c.passed)}</td>"]) + "</tr>")
    return ("<table class='checks'><tr><th>check</th><th>measured</th><th>target</th>"
            "<th>why this target</th><th>result</th></tr>" + "".join(rows) + "</table>")


def paragraphs(text: str) -> str:
    """Plain text as paragraphs (blank lines separate them)."""
    return "".join(f"<p>{_inline(p.strip())}</p>" for p in re.split(r"\n\s*\n", text)
                   if p.strip())


def section_html(sec: SectionResult) -> str:
    """One section: title with badge and time, purpose, robot note, checks, text, tables,
    figures with captions."""
    parts = [f"<section id='{esc(sec.key)}'>",
             f"<h2>{esc(sec.title)} {badge(sec.passed)}</h2>",
             f"<p class='purpose'>{_inline(sec.purpose)}</p>",
             f"<p class='time'>section key <code>{esc(sec.key)}</code>, took "
             f"{sec.elapsed_s:.1f} s</p>"]
    if sec.robot_note:
        parts.append(f"<p class='note'>Robot: {_inline(sec.robot_note)}</p>")
    if sec.checks:
        parts.append(check_table(sec.checks))
    if sec.text:
        parts.append(paragraphs(sec.text))
    parts += [table_html(t) for t in sec.tables]
    for f in sec.figures:
        parts.append(f"<figure><img src='{esc(f.file)}' alt='{esc(f.caption)}'>"
                     f"<figcaption>{_inline(f.caption)}</figcaption></figure>")
    parts.append("</section>")
    return "\n".join(parts)


def markdown_body(md: str) -> list[str]:
    """A small markdown subset (``#`` headings, ``|`` tables, ``![alt](src)`` images,
    paragraphs, ``code`` spans) as HTML blocks."""
    out: list[str] = []
    lines = md.splitlines()
    i = 0
    while i < len(lines):
        ln = lines[i]
        if ln.startswith("#"):
            level = min(6, len(ln) - len(ln.lstrip("#")))
            out.append(f"<h{level}>{_inline(ln.lstrip('#').strip())}</h{level}>")
        elif ln.startswith("|"):
            tbl = []
            while i < len(lines) and lines[i].startswith("|"):
                tbl.append(tuple(c.strip() for c in lines[i].strip().strip("|").split("|")))
                i += 1
            width = len(tbl[0])
            body = tuple((r + ("",) * width)[:width] for r in tbl[2:])
            out.append(table_html(Table(header=tbl[0], rows=body)))
            continue
        elif ln.startswith("!["):
            alt = ln[2:ln.index("]")] if "]" in ln else ""
            src = ln[ln.index("(") + 1: ln.rindex(")")]
            out.append(f"<p><img src='{esc(src)}' alt='{esc(alt)}'></p>")
        elif ln.strip():
            out.append(f"<p>{_inline(ln)}</p>")
        i += 1
    return out


def markdown_page(md: str, title: str) -> str:
    """A complete page from the markdown subset of :func:`markdown_body`."""
    return document(title, markdown_body(md))
