"""The pieces every hafpipe HTML page is made of: escaping, numbers, tables, the frame.

Everything that comes from a user (file names, paths, warnings, config
values, error messages) goes through :func:`esc` (text) or :func:`url`
(a relative link); numbers through :func:`num`. A page is
:func:`document` around its sections: inline CSS, no external resource.
"""
from __future__ import annotations

import html
import json
import math
from urllib.parse import quote

#: What a missing value shows (no estimate, no uncertainty, …).
DASH = "—"

CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;
 color:#1d1d1f;background:#f6f6f4}
main{max-width:1280px;margin:0 auto;padding:18px 24px 48px}
h1{font-size:22px;margin:8px 0 2px}h2{font-size:17px;margin:28px 0 8px;
 border-bottom:1px solid #ddd;padding-bottom:3px}
.sub{color:#666;margin:0 0 10px}
table{border-collapse:collapse;background:#fff;margin:4px 0 8px}
th,td{border:1px solid #ddd;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#eee;font-weight:600}td.n{text-align:right;font-variant-numeric:tabular-nums}
code,pre,.m{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:12px}
pre{background:#fff;border:1px solid #ddd;padding:8px;overflow:auto;max-height:420px}
.sw{display:inline-block;width:11px;height:11px;border-radius:2px;margin-right:5px;
 vertical-align:-1px;border:1px solid #0003}
.warn{background:#fff4d6;border:1px solid #e8c56a;padding:6px 10px;margin:4px 0}
.bad{color:#a1001a}.ok{color:#176b2c}.muted{color:#888}
.pics{display:grid;grid-template-columns:repeat(auto-fill,minmax(560px,1fr));gap:14px}
figure{margin:0;background:#fff;border:1px solid #ddd;padding:6px}
figure img{width:100%;height:auto;display:block}figcaption{color:#555;font-size:13px;
 padding-top:4px}
.bar{display:inline-block;height:10px;background:#7a9cc6;vertical-align:middle}
canvas{background:#fff;border:1px solid #ddd;cursor:grab;touch-action:none;max-width:100%}
details>summary{cursor:pointer;color:#345}
table.mx{border:0;margin:0;background:none}table.mx td{border:0;padding:0 0 0 10px;
 text-align:right;font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:12px}
figure.wide{grid-column:1/-1}td.pair{white-space:nowrap}
.charts{display:flex;flex-wrap:wrap;gap:10px 30px}table.kv>tbody>tr>td:first-child{font-weight:600;white-space:nowrap}
"""


def esc(value) -> str:
    """``value`` as HTML text (``&``, ``<``, ``>`` and quotes escaped)."""
    return html.escape("" if value is None else str(value), quote=True)


def url(relative: str) -> str:
    """A relative link, percent-encoded (spaces, ``#``, ``?``) and escaped for an attribute."""
    return esc(quote(relative, safe="/"))


def num(value, digits: int = 3, unit: str = "") -> str:
    """A number with ``digits`` significant digits (:data:`DASH` for None/NaN,
    ``nan``-free); ``unit`` appended."""
    if value is None or isinstance(value, bool):
        return DASH if value is None else esc(value)
    try:
        v = float(value)
    except (TypeError, ValueError):
        return esc(value)
    if not math.isfinite(v):
        return DASH
    text = f"{v:.{digits}g}" if abs(v) < 10 ** digits else f"{v:.0f}"
    return esc(text + (f" {unit}" if unit else ""))


def swatch(rgb) -> str:
    """A small square of colour ``rgb`` (0–255)."""
    r, g, b = (int(c) for c in rgb)
    return f'<span class="sw" style="background:rgb({r},{g},{b})"></span>'


def matrix(M, digits: int = 4) -> str:
    """A small matrix as a borderless table of right-aligned monospaced
    cells (``<table class="mx">``), or :data:`DASH`."""
    if M is None:
        return DASH
    rows = "".join("<tr>" + "".join(f"<td>{esc(f'{float(v):.{digits}g}')}</td>" for v in row)
                   + "</tr>" for row in M)
    return f'<table class="mx">{rows}</table>'



def table(head, rows, attrs: str = "") -> str:
    """An HTML table: ``head`` (already-escaped cells; None: no header row), ``rows`` of already-escaped
    cells (a cell ``(html, cls)`` gets that class; a row ``(cells, row_attrs)``
    those attributes)."""
    out = [f"<table{attrs}>"]
    if head:
        out.append("<tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>")
    for row in rows:
        row_attrs = ""
        if isinstance(row, tuple) and len(row) == 2 and isinstance(row[1], str) \
                and isinstance(row[0], list):
            row, row_attrs = row
        cells = []
        for c in row:
            if isinstance(c, tuple):
                cells.append(f'<td class="{c[1]}">{c[0]}</td>')
            else:
                cells.append(f"<td>{c}</td>")
        out.append(f"<tr{row_attrs}>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def json_script(element_id: str, data) -> str:
    """``data`` as a JSON ``<script type="application/json">`` block (``</`` escaped)."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return f'<script type="application/json" id="{esc(element_id)}">{text}</script>'


def document(title: str, body: str, generator: str = "", script: str = "") -> str:
    """A whole page: ``<head>`` with the inline CSS and ``generator`` meta tag,
    ``body`` (HTML) inside ``<main>``, then ``script`` (inline JS)."""
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        generator,
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(title)}</title>", f"<style>{CSS}</style>", "</head>", "<body><main>",
        body, "</main>", f"<script>{script}</script>" if script else "", "</body></html>", ""])
