"""The page of a batch (``OUT/report.html``): one row per pair, and its charts.

:func:`batch_page` turns the rows :mod:`hafpipe.eval.batch_report`
gathered into the HTML: counts by status, the table (pair, linked to its
own ``report.html`` when there is one; status; planes; ground-truth
planes found and their normal errors where truth exists; spurious planes;
seconds; the one-line error of a failed pair) and inline SVG charts of
planes, time and mean normal error per pair.
"""
from __future__ import annotations

from .page import DASH, document, esc, num, table, url
from .svg import bar_chart

#: Colour of each status in the table and the charts.
STATUS_COLOURS = {"done": "#3c8c4b", "no_plane": "#c08a1e", "failed": "#b3243a",
                  "not made": "#888888"}


def _status(row) -> str:
    st = row.get("status") or "unknown"
    return f'<span style="color:{STATUS_COLOURS.get(st, "#555")}">{esc(st)}</span>'


def _truth_cells(row) -> list:
    t = row.get("truth")
    if not t:
        note = row.get("truth_error")
        return [(DASH, "n"), f'<span class="muted">{esc(note)}</span>' if note else DASH,
                (DASH, "n"), (DASH, "n")]
    errs = ", ".join(f"{esc(k)} {num(v, 2, '°')}" for k, v in t["normal_errors"].items())
    return [(esc(f"{t['n_found']}/{t['n_truth']}"), "n"), errs or DASH,
            (num(t["mean_normal_error_deg"], 3, "°"), "n"), (esc(t["n_spurious"]), "n")]


def batch_page(name: str, rows: list, source: str) -> str:
    """The HTML of a batch's page.

    Parameters
    ----------
    name : str
        The batch's name (its folder's).
    rows : list of dict
        Per pair: ``name``, ``folder``, ``status``, ``error``, ``seconds``,
        ``n_planes``, ``report`` (the pair's page relative to ``OUT``, or
        None), optionally ``truth`` (:func:`hafpipe.eval.batch_report.score_pair`)
        or ``truth_error``.
    source : str
        Where the rows come from (``batch.json`` or ``pair folders``).

    Returns
    -------
    str
    """
    counts: dict = {}
    for r in rows:
        counts[r.get("status") or "unknown"] = counts.get(r.get("status") or "unknown", 0) + 1
    sub = f"{len(rows)} pair{'s' if len(rows) != 1 else ''}: " + ", ".join(
        f"{n} {esc(k)}" for k, n in counts.items()) + f" (from {esc(source)})"
    body = [f"<h1>hafpipe batch: {esc(name)}</h1>", f'<p class="sub">{sub}</p>']
    scored = [r for r in rows if r.get("truth")]
    if scored:
        errs = [e for r in scored for e in r["truth"]["normal_errors"].values() if e is not None]
        found = sum(r["truth"]["n_found"] for r in scored)
        total = sum(r["truth"]["n_truth"] for r in scored)
        body.append(f"<p>Ground truth ({esc(scored[0]['truth']['sequence'])}, the rules of "
                    f"<code>hafpipe eval planes</code>): {found} of {total} ground-truth planes "
                    f"found in {len(scored)} pair{'s' if len(scored) != 1 else ''}; mean normal error "
                    f"{num(sum(errs) / len(errs) if errs else None, 3, '°')}.</p>")
    truth = bool(scored) or any(r.get("truth_error") for r in rows)
    head = ["pair", "status", "planes",
            *(["truth found", "normal error per plane", "mean normal error", "spurious"]
              if truth else []), "seconds", "message"]
    trs = []
    for r in rows:
        link = (f'<a href="{url(r["report"])}">{esc(r["name"])}</a>' if r.get("report")
                else esc(r["name"]))
        trs.append(([(link, "pair"), _status(r), (num(r.get("n_planes")), "n"),
                     *(_truth_cells(r) if truth else []),
                     (num(r.get("seconds")), "n"),
                     f'<span class="bad">{esc(r["error"])}</span>' if r.get("error") else ""],
                    f' id="pair-{esc(r["name"])}"'))
    body += ["<h2>Pairs</h2>", table(head, trs, ' class="pairs"'), "<h2>Charts</h2>",
             '<div class="charts">']
    labels = [r["name"] for r in rows]
    colours = [STATUS_COLOURS.get(r.get("status"), "#555") for r in rows]
    body.append(bar_chart(labels, [r.get("n_planes") for r in rows], "Planes per pair",
                          colors=colours))
    body.append(bar_chart(labels, [r.get("seconds") for r in rows], "Seconds per pair", "s",
                          colors=colours))
    if scored:
        body.append(bar_chart(labels, [(r.get("truth") or {}).get("mean_normal_error_deg")
                                       for r in rows], "Mean normal error per pair", "°"))
    body.append("</div>")
    body.append('<p class="muted">Seconds: the batch\'s wall time per pair when batch.json '
                "has it, else the sum of the stage times each pair's files record. "
                "<code>hafpipe batch-report OUT</code> rewrites this page.</p>")
    return document(f"hafpipe batch: {name}", "\n".join(body))
