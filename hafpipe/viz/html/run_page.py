"""The page of one run (``DIR/report.html``): what the run folder holds, on one page.

:func:`run_page` turns what :mod:`hafpipe.stages.report` gathered into the
HTML: warnings first, the pictures (thumbnails linking to the full files),
the planes table (support, normal, its uncertainty when the summary has
one, RMS), H by every method, the 3D view, F and calibration, stage times,
inputs and the resolved config. Every user-controlled string is escaped;
a value that is absent shows :data:`~hafpipe.viz.html.page.DASH`.
"""
from __future__ import annotations

from pathlib import PurePath

from ..colors import plane_color_rgb
from .page import DASH, document, esc, matrix, num, swatch, table, url
from .viewer import VIEWER_JS, viewer_block

WIDE = ' class="wide"'
#: Keys of ``summary.json``'s ``fundamental`` shown apart (F as a matrix).
F_SHOWN = ("F", "source", "n_inliers")


def _name(path) -> str:
    return PurePath(str(path)).name if path else DASH


def _sigma_pair(value) -> str:
    """A transfer σ: a number, or ``{median, max}`` as "median / max"."""
    if isinstance(value, dict):
        return f"{num(value.get('median'))} / {num(value.get('max'))}"
    return num(value)


def _plane_cell(pid) -> str:
    return f"{swatch(plane_color_rgb(int(pid)))}{esc(pid)}"


def planes_table(planes: list) -> str:
    """One row per plane of ``summary.json`` (``<tr id="plane-<id>">``)."""
    rows = []
    for p in planes:
        u = p.get("uncertainty") or {}
        method = p.get("normal_method")
        rms = (p.get("rms_px") or {})
        best = rms.get(method) if method in rms else min(
            (v for v in rms.values() if v is not None), default=None)
        n = p.get("normal")
        rows.append(([_plane_cell(p["id"]), (esc(p.get("n_inliers")), "n"),
                      esc(" ".join(f"{v:+.4f}" for v in n)) if n else DASH,
                      esc(method) if method else DASH,
                      (num(u.get("normal_sigma_deg"), unit="°") if u else DASH, "n"),
                      (_sigma_pair(u.get("transfer_sigma_px")) if u else DASH, "n"),
                      esc(u.get("method")) if u.get("method") else DASH,
                      (num(best), "n")],
                     f' id="plane-{esc(p["id"])}"'))
    return table(["plane", "support (inliers)", "normal (camera 1)", "normal from",
                  "normal σ", "transfer σ px (median / max)", "σ of", "RMS px"], rows,
                 ' class="planes"')


def methods_table(planes: list, estimates: list) -> str:
    """H of every plane by every method (``<tr id="h-<plane>-<method>">``):
    ``estimates.json`` when read, else the summary's."""
    by_id = {e["id"]: e for e in estimates}
    rows = []
    for p in planes:
        methods = (by_id.get(p["id"]) or {}).get("methods") or {
            spec: {"H": H, "rms_px": (p.get("rms_px") or {}).get(spec)}
            for spec, H in (p.get("H") or {}).items()}
        for spec, e in methods.items():
            H = e.get("H")
            if H is not None and H[2][2]:
                H = [[v / H[2][2] for v in row] for row in H]
            note = e.get("error") or (f"ACs: {e['affine_source']}" if e.get("affine_source")
                                      else "")
            rows.append(([_plane_cell(p["id"]), f"<code>{esc(spec)}</code>", matrix(H),
                         (num(e.get("n_inliers")), "n"), (num(e.get("rms_px")), "n"),
                         (num(e.get("median_px")), "n"),
                         (_sigma_pair(e.get("transfer_sigma_px")), "n"),
                         (num(None if e.get("seconds") is None else 1000 * e["seconds"]),
                          "n t"),
                         f'<span class="bad">{esc(note)}</span>' if e.get("error")
                         else esc(note)], f' id="h-{esc(p["id"])}-{esc(spec)}"'))
    return table(["plane", "method", "H (H₃₃ = 1)", "inliers", "RMS px", "median px",
                  "transfer σ px", "ms", "note"], rows, ' class="methods"')


def times_table(stage_seconds: dict, wall_seconds: dict) -> str:
    """Each stage's recorded seconds and this invocation's wall seconds, with a bar
    (timing cells have the class ``t``: ``tests/compare_runs.py`` blanks them)."""
    names = list(dict.fromkeys([*wall_seconds, *stage_seconds]))
    top = max([v for v in [*stage_seconds.values(), *wall_seconds.values()] if v] or [1.0])
    rows = []
    for n in names:
        rec, wall = stage_seconds.get(n), wall_seconds.get(n)
        w = (wall if wall is not None else rec) or 0.0
        rows.append([esc(n), (num(rec), "n t"), (num(wall), "n t"),
                     (f'<span class="bar" style="width:{int(240 * w / top)}px"></span>', "t")])
    total = sum(v for v in wall_seconds.values() if v)
    rows.append(["<b>total</b>", (num(sum(v for v in stage_seconds.values() if v)), "n t"),
                 (num(total), "n t"), ""])
    return table(["stage", "seconds (recorded in its file)", "wall seconds (this run)", ""],
                 rows)


def geometry_section(s, calibration: dict | None) -> str:
    """F (its source, inliers, the planar/general decision and its evidence
    when the summary has them) and the calibration."""
    out = []
    fund = s.fundamental
    if fund:
        rows = [["source", esc(fund.get("source"))],
                ["inliers", esc(fund.get("n_inliers"))]]
        rows += [[esc(k), f"<code>{esc(v)}</code>"] for k, v in fund.items() if k not in F_SHOWN]
        out += ["<h3>Epipolar geometry</h3>",
                table(None, rows + [["F", matrix(fund.get("F"))]], ' class="kv"')]
    else:
        out.append('<p class="muted">No fundamental matrix (the run stopped before it).</p>')
    if calibration:
        rows = [["calibration from", esc(s.calibration)]]
        rows += [[k, matrix(calibration[k]) if k != "t" else matrix([calibration[k]])]
                 for k in ("K1", "K2", "R", "t")]
        if s.focal_check:
            rows.append(["focal check", f"<code>{esc(s.focal_check)}</code>"])
        out += ["<h3>Calibration</h3>", table(None, rows, ' class="kv"')]
    else:
        out.append('<p class="muted">Uncalibrated: no K, R, t and no normals (give --cameras, '
                   '--focal-px or photos with an EXIF focal length).</p>')
    return "\n".join(out)


def inputs_table(inputs: dict) -> str:
    """The images (name, size, path, sha256), cameras and matches file of the run."""
    rows = []
    for key in ("image1", "image2"):
        im = inputs.get(key) or {}
        rows.append([key, esc(_name(im.get("path"))),
                     esc(f"{im.get('width')}×{im.get('height')}"),
                     f"<code>{esc(im.get('path'))}</code>",
                     f"<code>{esc((im.get('sha256') or '')[:16])}</code>"])
    cams = inputs.get("cameras") or {}
    for i, f in enumerate(cams.get("files") or []):
        rows.append([f"camera {i + 1}", esc(_name(f)), "", f"<code>{esc(f)}</code>", ""])
    mf = inputs.get("matches_file")
    if mf:
        rows.append(["matches", esc(_name(mf.get("path"))), "",
                     f"<code>{esc(mf.get('path'))}</code>",
                     f"<code>{esc((mf.get('sha256') or '')[:16])}</code>"])
    if inputs.get("focal"):
        rows.append(["focal", "", "", f"<code>{esc(inputs['focal'])}</code>", ""])
    return table(["", "file", "size", "path", "sha256"], rows)


def config_block(cfg: dict) -> str:
    """The resolved config, one ``section.key = value`` row per option (collapsed)."""
    rows = []
    for sec, opts in cfg.items():
        items = opts.items() if isinstance(opts, dict) else [("", opts)]
        for k, v in items:
            rows.append([f"<code>{esc(sec)}.{esc(k)}</code>", f"<code>{esc(v)}</code>"])
    return ("<details><summary>config.resolved (the options the files were made with)"
            "</summary>" + table(["option", "value"], rows) + "</details>")


def pictures_block(pictures: list, links: list) -> str:
    """The thumbnails (``data:`` URIs) linking to the full pictures, and other files."""
    if not pictures and not links:
        return '<p class="muted">No pictures: the render stage did not run for these files.</p>'
    out = ['<div class="pics">', *map(pictures_figure, pictures), "</div>"]
    if links:
        out.append(links_line(links))
    return "\n".join(out)


def pictures_figure(p: dict) -> str:
    """One picture: its thumbnail linking to the full file, and its caption."""
    return (f'<figure{WIDE if p.get("wide") else ""}><a href="{url(p["href"])}">'
            f'<img src="{p["thumb"]}" alt="{esc(p["caption"])}"></a>'
            f'<figcaption>{esc(p["caption"])} — <a href="{url(p["href"])}">{esc(p["href"])}</a>'
            " (full size)</figcaption></figure>")


def links_line(links: list) -> str:
    """A line of links to further files (the 3D exports)."""
    return "<p>3D files: " + ", ".join(f'<a href="{url(h)}">{esc(h)}</a>' for h in links) + "</p>"


def run_page(summary, estimates: list, pictures: list, links: list, scene: dict | None,
             calibration: dict | None, generator: str = "") -> str:
    """The HTML of a run's page.

    Parameters
    ----------
    summary : hafpipe.io.results.Summary
    estimates : list of dict
        ``estimates.json``'s planes (empty: the summary's H and RMS are shown).
    pictures : list of dict
        ``{href, caption, thumb, wide}``: the full picture relative to the
        run folder, its caption, a ``data:`` URI thumbnail and whether it is
        wide (two images side by side: shown across the page).
    links : list of str
        Further files to link (relative to the run folder).
    scene : dict or None
        ``{xyz, labels}`` for the interactive view (None: no view).
    calibration : dict or None
        ``K1``, ``K2``, ``R``, ``t`` as lists, for a calibrated run.
    generator : str
        The ``<meta name="generator">`` tag
        (:meth:`hafpipe.io.results.ReportPage.generator_tag`).

    Returns
    -------
    str
    """
    s = summary
    im1 = _name((s.inputs.get("image1") or {}).get("path"))
    im2 = _name((s.inputs.get("image2") or {}).get("path"))
    sub = (f"{s.n_matches} matches ({esc(s.match_source)}), {s.n_planes} plane"
           f"{'s' if s.n_planes != 1 else ''}, "
           + (f"calibrated from {esc(s.calibration)}" if s.calibrated else "uncalibrated"))
    body = [f"<h1>hafpipe: {esc(im1)} → {esc(im2)}</h1>", f'<p class="sub">{sub}</p>']
    body.append("<h2>Warnings</h2>")
    body += ([f'<div class="warn">{esc(w)}</div>' for w in s.warnings] or
             ['<p class="ok">None.</p>'])
    pics = [p for p in pictures if not p["href"].endswith("scene.png")]
    scene_pic = [p for p in pictures if p["href"].endswith("scene.png")]
    body += ["<h2>Pictures</h2>", pictures_block(pics, [])]
    body += ["<h2>Planes</h2>"]
    if s.planes:
        body += [planes_table(s.planes), "<h3>H by every method</h3>",
                 methods_table(s.planes, estimates)]
    else:
        body.append('<p class="muted">No plane found.</p>')
    body.append("<h2>3D scene</h2>")
    figs = [pictures_figure(p) for p in scene_pic]
    if scene:
        figs.append(f"<figure>{viewer_block(scene)}<figcaption>Interactive: drag to turn, "
                    f"wheel to zoom; an even subsample of {len(scene['xyz'])} plane points, "
                    "triangulated in camera 1.</figcaption></figure>")
    if figs:
        body += ['<div class="pics">', *figs, "</div>"]
    if links:
        body.append(links_line(links))
    if not (figs or links):
        body.append('<p class="muted">No 3D scene (needs a calibrated run with normals).</p>')
    body += ["<h2>Geometry</h2>", geometry_section(s, calibration),
             "<h2>Stage times</h2>", times_table(s.stage_seconds or {}, s.wall_seconds or {}),
             "<h2>Inputs</h2>", inputs_table(s.inputs), "<h2>Configuration</h2>",
             config_block(s.config or {})]
    from ... import __version__

    body.append(f'<p class="muted">Written by hafpipe {esc(__version__)} '
                "(<code>hafpipe report --out DIR</code> rewrites it).</p>")
    return document(f"hafpipe report: {im1} → {im2}", "\n".join(body), generator,
                    VIEWER_JS if scene else "")
