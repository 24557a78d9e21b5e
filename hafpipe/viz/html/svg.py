"""Small inline SVG charts for the HTML pages (no plotting library, no file)."""
from __future__ import annotations

import math

from .page import esc


def bar_chart(labels, values, title: str, unit: str = "", colors=None,
              width: int = 560, bar: int = 16) -> str:
    """A horizontal bar chart as an ``<svg>`` element.

    Parameters
    ----------
    labels : sequence of str
        One per bar (escaped here).
    values : sequence of float or None
        Bar lengths; None or NaN draws no bar and a "—".
    title : str
        Shown above the bars.
    unit : str
        Appended to each value's text.
    colors : sequence of str, optional
        A CSS colour per bar (default a blue).
    width : int; bar : int
        Width of the chart and height of a bar (px).

    Returns
    -------
    str
        The SVG markup (``role="img"``, with a ``<title>``).
    """
    vals = [v if v is not None and math.isfinite(v) else None for v in values]
    top = max((v for v in vals if v is not None), default=0.0) or 1.0
    left, right, head = 150, 70, 24
    span = width - left - right
    height = head + len(vals) * (bar + 4) + 6
    out = [f'<svg role="img" width="{width}" '
           f'height="{height}" viewBox="0 0 {width} {height}" font-size="12" '
           f'font-family="system-ui,sans-serif"><title>{esc(title)}</title>',
           f'<text x="0" y="15" font-weight="600">{esc(title)}</text>']
    for i, (lab, v) in enumerate(zip(labels, vals)):
        y = head + i * (bar + 4)
        colour = colors[i] if colors else "#7a9cc6"
        out.append(f'<text x="{left - 6}" y="{y + bar - 4}" text-anchor="end">{esc(lab)}</text>')
        if v is None:
            out.append(f'<text x="{left + 4}" y="{y + bar - 4}" fill="#888">—</text>')
            continue
        w = max(1.0, span * v / top) if v > 0 else 0.0
        text = f"{v:.3g}" + (f" {unit}" if unit else "")
        out.append(f'<rect x="{left}" y="{y}" width="{w:.1f}" height="{bar}" '
                   f'fill="{esc(colour)}"></rect>')
        out.append(f'<text x="{left + w + 4:.1f}" y="{y + bar - 4}">{esc(text)}</text>')
    out.append("</svg>")
    return "\n".join(out)
