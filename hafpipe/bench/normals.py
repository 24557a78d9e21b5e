"""``hafpipe bench normals`` — measured surface normals and RHE on real pipeline runs.

Barath & Hajder, section 4.2 (Figs. 4–6, Tables 1–3) show the plane normals
of the real pairs and the reprojection errors of HA, HAF, RHE AVG/MIN
against OpenCV. This benchmark measures the same quantities with the
pipeline (``hafpipe run``), on two kinds of data:

1. **data_samples** (the rendered building corner, exact ground truth):
   the found planes are matched to the true planes by the label image
   (:func:`match_planes`), then per true plane
   * the angular error of the normal from every method's H
     (:func:`hafpipe.geometry.normals.normal_from_homography`), target < 1°;
   * the median angular error of the per-point normals of each AC source
     (:func:`hafpipe.geometry.normals.normals_from_affines`) and of their robust mean;
   * the mean transfer error of every method's H against the true H on the
     plane's points (``mean ‖H x1 − H_true x1‖``, 0 for the truth; target
     for RHE MIN < 1 px), with the ratio to OpenCV (the paper's Table 3), and
     the RMS error against the matched points (the paper's metric; the true
     H gives the noise floor).
2. **VGG Model House** pairs (calibrated, no plane truth): the planes found,
   which is which (:func:`classify_planes`: by the angle of the normal to
   the vertical of the reconstruction, taken from its 3D line segments,
   :func:`vertical_from_lines`), and the angles between the wall and ground
   normals (truth 90°) for the normals from every method's H and from each
   AC source's per-point normals. Also the angle of each normal to the
   reference direction given by the 3D lines (vertical for the ground, the
   horizontal perpendicular to the house's long edges for the front wall).
   Every pair runs with the given preset and, when a side wall is missing
   there, once more with the documented :data:`SIDE_WALL_VARIANT` — on
   every pair alike.
3. **RHE speed** on real patches: the batched RHE against the paper's
   brute-force loop (reusing :mod:`hafpipe.bench.rhe_speed`) on Delaunay
   edges of the Model House front wall (else of the sample's left wall),
   against the paper's "about half a second".

The pipeline runs are cached as ordinary run folders under ``--work``
(fingerprinted stages are skipped on reruns); ``normals.md`` and
``normals.csv`` go to ``--out``.
"""
from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from ..errors import InputError
from ..report import host_summary
from .normals_geometry import (CLASS_TOL_DEG, PlaneMatch, angle_deg, axis_angle_deg,
                               classify_planes, labels_at, long_horizontal_from_lines,
                               match_planes, rms_transfer, vertical_from_lines)
from .normals_report import (CSV_HEADER, command_line, csv_text, fmt, house_section,
                             samples_section, speed_section)
from .normals_runs import (BENCH_OVERRIDES, DEFAULT_DATA, METHODS, MODEL_HOUSE_PAIRS, SAMPLES,
                           SIDE_WALL_VARIANT, SOURCES, HouseRun, RunData, SamplePlane,
                           bench_config, ensure_run, house_references, load_run, measure_house,
                           measure_samples, rhe_speed_on_run)

__all__ = [
    "METHODS", "SOURCES", "BENCH_OVERRIDES", "SIDE_WALL_VARIANT", "MODEL_HOUSE_PAIRS",
    "CLASS_TOL_DEG", "CSV_HEADER", "DEFAULT_DATA", "InputError", "PlaneMatch", "RunData",
    "SamplePlane", "HouseRun", "angle_deg", "axis_angle_deg", "labels_at", "match_planes",
    "rms_transfer", "vertical_from_lines",
    "long_horizontal_from_lines", "classify_planes", "bench_config", "ensure_run", "load_run",
    "measure_samples", "measure_house", "house_references", "rhe_speed_on_run", "csv_text",
    "fmt", "command_line", "NormalsResult", "evaluate", "run",
]

# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------

@dataclass
class NormalsResult:
    """What :func:`evaluate` measured.

    Attributes
    ----------
    sample_root : the data_samples run folder.
    sample_planes : list of :class:`SamplePlane`, one per true plane.
    unmatched : found planes of the sample that match no true plane.
    house_runs : list of :class:`HouseRun` (preset, then variant runs).
    notes : lines for the Model House section.
    speed : the RHE timing (:class:`~hafpipe.bench.rhe_speed.RHESpeed`) or None,
        with ``speed_where`` (the plane timed), ``n_edges`` and ``worst``
        (see :func:`rhe_speed_on_run`).
    """

    sample_root: Path
    sample_planes: list
    unmatched: list
    house_runs: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    speed: object = None
    speed_where: str = ""
    n_edges: int = 0
    worst: dict = field(default_factory=dict)


def evaluate(cfg: dict, variant_cfg: dict, work, data_root=None, pairs=MODEL_HOUSE_PAIRS,
             rhe_pairs: int = 10, force: bool = False, samples=SAMPLES,
             progress=None) -> NormalsResult:
    """Run (or reuse) the pipeline runs and measure them.

    Parameters
    ----------
    cfg : configuration of every run (:func:`bench_config`).
    variant_cfg : the same with :data:`SIDE_WALL_VARIANT`, for the Model House
        pairs rerun when a side wall is missing.
    work : folder of the cached run folders.
    data_root, pairs, rhe_pairs, force, samples, progress : see :func:`run`.
    """
    from ..datasets.sample import read_sample
    from ..io import read_image

    work = Path(work)
    data_root = Path(data_root) if data_root is not None else DEFAULT_DATA

    # 1. data_samples
    truth = read_sample(samples).truth
    root = ensure_run(truth.path("image_1"), truth.path("image_2"),
                      (truth.path("camera_1"), truth.path("camera_2")),
                      work / "data_samples", cfg, force=force, progress=progress)
    labels_img = read_image(truth.path("labels_1"))[0]
    sample_planes, unmatched = measure_samples(load_run(root), truth, labels_img)
    result = NormalsResult(root, sample_planes, unmatched)

    # 2. Model House
    house_runs, notes = result.house_runs, result.notes
    seq = data_root / "vgg" / "model_house"
    speed_src = None
    if not seq.is_dir():
        notes.append(f"Skipped: `{seq}` is absent (the shared data folder is not on this "
                     "machine).")
    else:
        from ..datasets.vgg import read_sequence

        sequence = read_sequence(seq)
        views = {v.id: v for v in sequence.views}
        by_pair = {}
        for a, b in pairs:
            v1, v2 = views.get(a), views.get(b)
            if v1 is None or v2 is None or None in (v1.image, v2.image, v1.P, v2.P):
                notes.append(f"Pair {a}→{b}: files missing, skipped.")
                continue
            img1, img2, cams = v1.image, v2.image, (v1.P, v2.P)
            vertical, long_dir, how = house_references(sequence, sequence.projection(v1))
            base = ensure_run(img1, img2, cams, work / f"model_house_{a}-{b}", cfg, force=force,
                              progress=progress)
            hr = measure_house(load_run(base), (a, b), "preset", vertical, long_dir, how)
            house_runs.append(hr)
            by_pair[a, b] = (img1, img2, cams, base, vertical, long_dir, how)
        if house_runs and any(r.plane_of("side wall") is None for r in house_runs):
            label_v = ", ".join(SIDE_WALL_VARIANT)
            notes.append(f"With the preset a side wall is missing on some pair, so every pair "
                         f"was also run with the documented setting `{label_v}` "
                         "(runs marked *).")
            for (a, b), (img1, img2, cams, base, vertical, long_dir, how) in by_pair.items():
                root_v = ensure_run(img1, img2, cams, work / f"model_house_{a}-{b}_variant",
                                    variant_cfg, seed_from=base, force=force,
                                    progress=progress)
                house_runs.append(measure_house(load_run(root_v), (a, b), label_v, vertical,
                                                long_dir, how))
        if house_runs and all(r.plane_of("side wall") is None for r in house_runs):
            notes.append("No run found a side wall (a plane with its normal within "
                         f"{CLASS_TOL_DEG:g}° of the house's long edges), so only the front "
                         "wall – ground angle has a 90° truth here.")
        for r in house_runs:
            if r.plane_of("front wall") is not None:
                speed_src = (r.root, r.plane_of("front wall"), r.references.get("front wall"),
                             f"Model House {r.name}, front wall (plane {r.plane_of('front wall')})")
                break

    # 3. RHE speed
    if rhe_pairs > 0:
        if speed_src is None:
            wl = next((sp for sp in sample_planes if sp.match is not None), None)
            if wl is not None:
                tp = truth.plane(wl.true_id)
                speed_src = (root, wl.match.found_id, tp.normal,
                             f"data_samples, {wl.name} (plane {wl.match.found_id})")
        if speed_src is not None:
            result.speed, result.n_edges, result.worst = rhe_speed_on_run(
                speed_src[0], speed_src[1], speed_src[2], n_pairs=rhe_pairs)
            result.speed_where = speed_src[3]
    return result


def run(out_dir, preset: str | None = "default", work=None, data_root=None,
        pairs=MODEL_HOUSE_PAIRS, overrides=(), rhe_pairs: int = 10, force: bool = False,
        samples=SAMPLES, progress=None) -> Path:
    """Run the benchmark; write ``normals.md`` and ``normals.csv`` into ``out_dir``.

    Parameters
    ----------
    out_dir : output folder (created).
    preset : configuration preset of every run (``configs/<preset>.toml``).
    work : folder of the cached run folders (default ``out/bench-normals``).
    data_root : the shared data folder (default ``../shared/data`` of the
        repository); Model House is skipped with a note when it is absent.
    pairs : Model House view pairs, e.g. ``(("000", "001"),)``.
    overrides : extra ``section.key=value`` for every run (reported).
    rhe_pairs : point pairs of the RHE timing (0: skip the timing).
    force : redo every pipeline stage.
    samples : the data_samples folder.
    progress : :class:`hafpipe.progress.Progress`, optional
        Hears the steps of every pipeline run (the matcher's views, …).

    Returns
    -------
    Path of ``normals.md``.
    """
    from ..io.atomic import write_text_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    work_arg = work
    work = Path(work) if work is not None else Path("out") / "bench-normals"
    started = datetime.now(timezone.utc)
    t0 = time.perf_counter()
    csv_rows: list = []
    overrides = tuple(overrides)
    cfg = bench_config(preset, overrides)
    variant_cfg = bench_config(preset, (*overrides, *SIDE_WALL_VARIANT))
    res = evaluate(cfg, variant_cfg, work, data_root, pairs, rhe_pairs, force, samples,
                   progress)

    text_samples = samples_section(res.sample_planes, res.unmatched, res.sample_root, csv_rows)
    notes = list(res.notes)
    if res.house_runs:
        first = res.house_runs[0]
        png = first.root / "render" / "normals.png"
        if png.exists():
            name = f"normals_model_house_{first.pair[0]}-{first.pair[1]}.png"
            shutil.copy2(png, out / name)
            notes.append(f"Normals drawn by the pipeline on pair {first.name}: "
                         f"[{name}]({name}) (from `{png}`).")
    text_house = house_section(res.house_runs, notes, csv_rows)
    text_speed = ""
    if res.speed is not None:
        text_speed = speed_section(res.speed, res.speed_where, res.n_edges, res.worst,
                                   csv_rows)

    params = dict(out=out_dir, preset=preset, overrides=overrides, pairs=tuple(pairs),
                  rhe_pairs=rhe_pairs, work=work_arg)
    head = ["# Surface normals and RHE on real pipeline runs (Barath & Hajder, 4.2)\n\n",
            f"Command: `{command_line(params)}`\n\n",
            f"Run: {started:%Y-%m-%d %H:%M} UTC on {host_summary()}; "
            f"{time.perf_counter() - t0:.0f} s (pipeline runs cached in `{work}`: a rerun "
            "skips their stages).\n\n",
            f"Every run: `hafpipe run … --config {preset or 'default'}` with "
            + ", ".join(f"`--set '{o}'`" for o in (*BENCH_OVERRIDES, *overrides))
            + ". Normals are in camera-1 coordinates, pointing away from camera 1. "
            "HA@SOURCE / HAF@SOURCE = HA / HAF on that AC source; RHE (NCC) = the edge "
            "with the best photo-consistency, RHE MIN = the edge with the lowest RMS on the "
            "plane's points (the paper's).\n\n"]
    md = "".join(head) + text_samples + "\n" + text_house + "\n" + text_speed
    write_text_atomic(out / "normals.csv", csv_text(csv_rows))
    return write_text_atomic(out / "normals.md", md)
