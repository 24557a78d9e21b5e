"""``hafpipe eval …`` — evaluations on real data: thin click commands over
:mod:`hafpipe.eval` (each command parses its options into the evaluation's
config and calls its ``run``)."""
from __future__ import annotations

from pathlib import Path

import click

from ..errors import InputError
from .params import NameList, NumberList
from .progress import reporter


def report_options(json_help: str):
    """DIRECTORY, --out, --json: the arguments every evaluation command takes."""
    def decorate(f):
        f = click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path),
                         default=None, help=json_help)(f)
        f = click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
                         default=Path("docs/results"), show_default=True,
                         help="Output folder.")(f)
        return click.argument("directory", type=click.Path(path_type=Path))(f)
    return decorate


#: --config of the evaluations that run the pipeline's stages.
config_option = click.option("--config", "config", default=None,
                             help="Config preset name (configs/NAME.toml) or TOML file.")


class RegisteredNames(NameList):
    """A comma-separated list of names checked against ``choices()`` when
    parsed (so that methods registered after import are accepted)."""

    def __init__(self, choices):
        super().__init__(None)
        self.choices_of = choices

    def convert(self, value, param, ctx):
        self.choices = list(self.choices_of())
        return super().convert(value, param, ctx)




@click.group("eval")
def eval_group():
    """Accuracy on real data sets with ground truth; markdown, CSV and JSON reports."""


# --------------------------------------------------------------------------
# vgg
# --------------------------------------------------------------------------
class VGGMethodList(click.ParamType):
    """Comma-separated method families or specs of ``eval vgg``
    (:func:`hafpipe.eval.vgg_methods.expand_methods`)."""

    name = "methods"

    def convert(self, value, param, ctx):
        from ..eval.vgg_methods import expand_methods

        if isinstance(value, (list, tuple)):
            return list(value)
        items = [v.strip() for v in str(value).split(",") if v.strip()]
        try:
            expand_methods(items)
        except InputError as exc:
            self.fail(str(exc), param, ctx)
        return items


def _vgg_families() -> str:
    from ..eval.vgg_methods import families

    return ", ".join(families())


@eval_group.command("vgg")
@report_options("Also write the JSON summary to this file.")
@config_option
@click.option("--pairs", type=click.IntRange(min=1), default=None,
              help="Evaluate only the first N consecutive pairs.")
@click.option("--draws", type=click.IntRange(min=1), default=20, show_default=True,
              help="Sparse draws per k and plane.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the 50 % split, the sparse draws and the 3D plane RANSAC.")
@click.option("--methods", type=VGGMethodList(), default=None,
              help=f"Comma-separated families ({_vgg_families()}; the family rhe is RHE's "
                   "three figures rhe-avg, rhe-min and rhe, the NCC pick) or single specs "
                   "(ha@refined, haf@sim3 for simulated 3 % ACs, rhe-avg, rhe-min, rhe-ncc "
                   "for the NCC figure alone, reported as rhe, …); default all.")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Folder of the match caches [default: OUT/cache/vgg-NAME].")
def vgg_command(directory, out_dir, json_path, config, pairs, draws, seed, methods, cache_dir):
    """The paper's real-data protocol (section 4.2) on a calibrated VGG sequence.

    Ground-truth planes from the 3D points; dense (50 % split, RANSAC
    methods, RHE) and sparse (k = 2…10 correspondences) protocols; writes
    vgg.md and vgg.csv into --out.

    DIRECTORY is one sequence, in the layout its authors publish (Model
    House, Corridor, Merton College, Library, Wadham, …), each file with or
    without a "<name>." prefix (house.p3d or p3d):

    \b
      [<name>.]NNN.<ext>      images (pgm, jpg, png, …) in images/ or DIRECTORY
      [<name>.]NNN.P          cameras in 3D/, 2D/ or DIRECTORY
      [<name>.]NNN.corners    corners in 2D/ or DIRECTORY
      [<name>.]nview-corners  tracks, * or -1 = unseen (or nview-corners~),
                              in 2D/, 3D/ or DIRECTORY
      [<name>.]p3d            3D points, in 3D/, 2D/ or DIRECTORY

    See docs/formats.md, "Data sets".

    \b
    Examples:
      hafpipe eval vgg ../shared/data/vgg/model_house --out docs/results --json docs/results/vgg.json
      hafpipe eval vgg ../shared/data/vgg/model_house --methods ha,haf,magsac --draws 5 --out /tmp/eval
    """
    from ..eval import vgg

    cfg = vgg.VGGConfig(preset=config, pairs=pairs, draws=draws, seed=seed)
    md = vgg.run(directory, out_dir, methods=methods, config=cfg, json_path=json_path,
                 cache_dir=cache_dir, progress=reporter())
    click.echo(f"wrote {md}")


# --------------------------------------------------------------------------
# adelaide
# --------------------------------------------------------------------------
def _adelaide_methods() -> list[str]:
    from ..eval.adelaide_segment import methods

    return list(methods())


def _adelaide_default(name: str):
    from ..eval.adelaide_segment import AdelaideOptions

    return getattr(AdelaideOptions, name)


@eval_group.command("adelaide")
@report_options("Write the JSON here [default: OUT/adelaide.json].")
@click.option("--methods", type=RegisteredNames(_adelaide_methods), default=None,
              help=f"Comma-separated, the first is the reported default "
                   f"({', '.join(_adelaide_methods())}) [default: all].")
@click.option("--seeds", type=click.IntRange(min=1), default=5, show_default=True,
              help="RANSAC seeds 0…N−1 per method; errors are means over them.")
@click.option("--repeats", type=click.IntRange(min=1), default=1, show_default=True,
              help="Timed repetitions of each run (median time reported).")
@click.option("--sequences", type=NameList(), default=None,
              help="Comma-separated subset of the sequences.")
@click.option("--find-threshold", type=click.FloatRange(min=0, min_open=True),
              default=_adelaide_default("find_threshold"), show_default=True,
              help="Sequential-RANSAC inlier threshold (px).")
@click.option("--assign-threshold", type=click.FloatRange(min=0, min_open=True),
              default=_adelaide_default("assign_threshold"), show_default=True,
              help="Reassignment threshold (px).")
@click.option("--min-support", type=click.IntRange(min=4),
              default=_adelaide_default("min_support"), show_default=True,
              help="Smallest plane (points).")
def adelaide_command(directory, out_dir, json_path, methods, seeds, repeats, sequences,
                     find_threshold, assign_threshold, min_support):
    """Multi-plane segmentation of AdelaideRMF's labelled correspondences.

    HA sequential RANSAC on photometrically refined ACs of the given points,
    reassignment and merging; baselines in the same run. Writes
    adelaide.md, adelaide.csv and adelaide.json into --out.

    DIRECTORY holds <seq>.mat and/or <seq>_pts.txt per sequence: one folder
    per sequence (DIRECTORY/<seq>/<seq>.mat), or side by side as the authors
    publish them (adelaidermf/<seq>.mat, images in
    adelaidermf_images/<seq>/img1.jpg and img2.jpg). Images: <seq>A.*/<seq>B.*, <seq>1.*/<seq>2.*,
    img1.*/img2.* (png, jpg, …), else img1/img2 of the .mat. Sequences with
    points only run the methods that need no image (dlt, dlt-plain,
    ha-neighbour); the others are then skipped. See docs/formats.md, "Data
    sets".

    \b
    Examples:
      hafpipe eval adelaide ../shared/data/adelaidermf_h --out docs/results --json docs/results/adelaide.json
      hafpipe eval adelaide ../shared/data/adelaidermf_h --sequences barrsmith,hartley --seeds 1 --out /tmp/eval
    """
    from ..eval import adelaide

    options = adelaide.AdelaideOptions(find_threshold=find_threshold,
                                       assign_threshold=assign_threshold,
                                       min_support=min_support)
    cfg = adelaide.AdelaideConfig(seeds=seeds, repeats=repeats, options=options)
    paths = adelaide.run(directory, out_dir, methods, cfg, sequences, json_path,
                         progress=reporter())
    click.echo(f"wrote {paths['md']}")


# --------------------------------------------------------------------------
# homogr
# --------------------------------------------------------------------------
def _homogr_methods() -> list[str]:
    from ..eval.homogr_methods import method_names

    return method_names()


def single_plane_options(name: str, pairs_help: str):
    """The options of the single-plane evaluations (``eval homogr``, ``eval oxford``)."""
    def decorate(f):
        for option in reversed([
            report_options(f"Write the JSON here [default: OUT/{name}.json]."),
            config_option,
            click.option("--methods", type=RegisteredNames(_homogr_methods), default=None,
                         help=f"Comma-separated ({', '.join(_homogr_methods())}) [default: "
                              "all; peers only where installed]."),
            click.option("--seeds", type=click.IntRange(min=1), default=3, show_default=True,
                         help="Seeds 0…N−1 per method; errors are means over them."),
            click.option("--pairs", type=NameList(), default=None, help=pairs_help),
            click.option("--threshold", type=click.FloatRange(min=0, min_open=True),
                         default=None, help="Inlier threshold (px) of every method "
                                            "[default: estimate.threshold]."),
            click.option("--sweep", type=NumberList(lambda t: t > 0,
                                                    "thresholds must be positive (px)"),
                         default=None, help="Comma-separated further thresholds (px) for "
                                            "the sensitivity table."),
            click.option("--cache", "cache_dir",
                         type=click.Path(file_okay=False, path_type=Path), default=None,
                         help=f"Folder of the match caches [default: OUT/cache/{name}]."),
        ]):
            f = option(f)
        return f
    return decorate


def _run_single_plane(run, directory, out_dir, json_path, config, methods, seeds, pairs,
                      threshold, sweep, cache_dir):
    """Call a single-plane evaluation's ``run`` with the options of
    :func:`single_plane_options`."""
    from ..eval.homogr import HomogrConfig

    cfg = HomogrConfig(preset=config, seeds=seeds, threshold=threshold, sweep=sweep or ())
    paths = run(directory, out_dir, methods=methods, config=cfg, pairs=pairs,
                json_path=json_path, cache_dir=cache_dir, progress=reporter())
    click.echo(f"wrote {paths['md']}")


@eval_group.command("homogr")
@single_plane_options("homogr", "Comma-separated subset of pairs.")
def homogr_command(directory, out_dir, json_path, config, methods, seeds, pairs, threshold,
                   sweep, cache_dir):
    """Single-homography accuracy on the homogr pairs (annotated validation points).

    ASIFT matches (cached), then OpenCV RANSAC / MAGSAC (and PoseLib /
    GC-RANSAC when installed) against hafpipe's DLT and HA (ASIFT and refined
    ACs). Writes homogr.md, homogr.csv and homogr.json into --out.

    DIRECTORY holds, per pair, <pair>A.*, <pair>B.* and <pair>_vpts.mat
    and/or <pair>_model.txt (+ <pair>_pts.txt): one folder per pair, or side
    by side as the authors publish them (adamA.png, adamB.png,
    adam_vpts.mat, …). A pair with only _model.txt is scored on a grid over
    image A. See docs/formats.md, "Data sets".

    \b
    Examples:
      hafpipe eval homogr ../shared/data/homogr --out docs/results --seeds 5 --sweep 1,3,4,6 --json docs/results/homogr.json
      hafpipe eval homogr ../shared/data/homogr --methods opencv,magsac,ha@refined --seeds 1 --out /tmp/eval
    """
    from ..eval import homogr

    _run_single_plane(homogr.run, directory, out_dir, json_path, config, methods, seeds, pairs,
                      threshold, sweep, cache_dir)


@eval_group.command("oxford")
@single_plane_options("oxford", "Comma-separated subset of pairs, e.g. 'graf 1-2,graf 1-3'.")
def oxford_command(directory, out_dir, json_path, config, methods, seeds, pairs, threshold,
                   sweep, cache_dir):
    """Single-homography accuracy on Oxford affine sequences (e.g. graf).

    The homogr protocol (same matches, methods, seeds and report) on pairs
    1 → 2 … 1 → 6 of a sequence, scored against the exact H1to<k>p over a
    dense grid of the overlap. Writes oxford.md, oxford.csv and oxford.json
    into --out.

    DIRECTORY is a sequence folder (img1.* … img6.*, H1to2p … H1to6p) or a
    folder of such folders. See docs/formats.md, "Data sets".

    \b
    Examples:
      hafpipe eval oxford ../shared/data/oxford_affine/graf --out docs/results --seeds 3 --json docs/results/oxford.json
      hafpipe eval oxford ../shared/data/oxford_affine --pairs 'graf 1-2' --seeds 1 --out /tmp/eval
    """
    from ..eval import oxford

    _run_single_plane(oxford.run, directory, out_dir, json_path, config, methods, seeds, pairs,
                      threshold, sweep, cache_dir)


@eval_group.command("crossval")
@click.option("--option", "option", required=True,
              help="The configuration option compared, SECTION.KEY (e.g. "
                   "estimate.magsac_cutoff).")
@click.option("--values", "values", required=True,
              help="Comma-separated candidate values (TOML values: 3, 5.0, \"msac\" or msac).")
@click.option("--homogr", "homogr_dir", type=click.Path(path_type=Path), default=None,
              help="A homogr folder (as for eval homogr).")
@click.option("--oxford", "oxford_dirs", type=click.Path(path_type=Path), multiple=True,
              help="An Oxford affine sequence or folder of them (as for eval oxford); "
                   "repeatable.")
@click.option("--adelaide", "adelaide_dir", type=click.Path(path_type=Path), default=None,
              help="An AdelaideRMF folder (as for eval adelaide): a segment.* option, "
                   "scored by ha's misclassification per sequence.")
@click.option("--planes", "planes_dirs", type=click.Path(path_type=Path), multiple=True,
              help="A calibrated VGG sequence (as for eval planes): a segment.* option, "
                   "scored by the target misses per pair; repeatable.")
@click.option("--methods", type=RegisteredNames(_homogr_methods), default=None,
              help="Comma-separated methods of eval homogr, e.g. dlt,ha@refined "
                   "(needed with --homogr / --oxford).")
@click.option("--seeds", type=click.IntRange(min=1), default=3, show_default=True,
              help="Seeds 0…N−1 per method and value.")
@config_option
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/results"), show_default=True,
              help="Output folder (and its cache/ of matches, shared with the evaluations).")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Write the JSON here [default: OUT/crossval-OPTION.json].")
def crossval_command(option, values, homogr_dir, oxford_dirs, adelaide_dir, planes_dirs,
                     methods, seeds, config, out_dir, json_path):
    """Choose an option's value on some data sets or pairs, score it on the others.

    Runs eval homogr / eval oxford once per candidate value (on the cached
    matches) and reports, per method, the in-sample choice and error, the
    leave-one-data-set-out and leave-one-pair-out choices and their errors
    on the held-out data. With --adelaide / --planes, a segment.* option
    instead: eval adelaide / eval planes once per value, and the in-sample,
    leave-one-sequence-out and leave-one-data-set-out figures. Writes
    crossval-OPTION.md, .csv and .json into --out.

    \b
    Example (in make eval):
      hafpipe eval crossval --option estimate.magsac_cutoff --values 2,3,5,8 --homogr ../shared/data/homogr --oxford ../shared/data/oxford_affine/graf --methods dlt,ha@refined --seeds 3 --out docs/results
    """
    from ..eval import crossval

    if adelaide_dir is not None or planes_dirs:
        if homogr_dir is not None or oxford_dirs:
            raise click.UsageError("--adelaide/--planes (segmentation) and --homogr/--oxford "
                                   "(single planes) are cross-validated in separate runs")
        from ..eval import crossval_segment

        seg = {}
        for kind, d in ([("adelaide", adelaide_dir)] if adelaide_dir is not None else []) + [
                ("planes", d) for d in planes_dirs]:
            name = d.resolve().name or kind
            if name in seg:
                raise click.UsageError(f"two data sets named {name!r}")
            seg[name] = (kind, d)
        paths = crossval_segment.run(option, crossval.parse_values(option, values), seg,
                                     seeds=seeds, preset=config, out_dir=out_dir,
                                     json_path=json_path, progress=reporter())
        click.echo(f"wrote {paths['md']}")
        return
    if not methods:
        raise click.UsageError("--methods is needed with --homogr / --oxford")
    datasets = {}
    for kind, d in ([("homogr", homogr_dir)] if homogr_dir is not None else []) + [
            ("oxford", d) for d in oxford_dirs]:
        name = d.resolve().name or kind
        if name in datasets:
            raise click.UsageError(f"two data sets named {name!r}: give folders of "
                                   f"different names")
        datasets[name] = (kind, d)
    paths = crossval.run(option, crossval.parse_values(option, values), datasets, methods,
                         seeds=seeds, preset=config, out_dir=out_dir, json_path=json_path,
                         progress=reporter())
    click.echo(f"wrote {paths['md']}")


@eval_group.command("wadham")
@report_options("Write the JSON here [default: OUT/wadham.json].")
@config_option
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override one pipeline option (repeatable).")
@click.option("--close", "close_px", type=click.FloatRange(min=0, min_open=True), default=2.0,
              show_default=True, help="Sampson distance (px) counted as explained.")
@click.option("--runs", "runs_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Folder of the run folders [default: OUT/cache/wadham-NAME].")
@click.option("--force", is_flag=True, help="Redo every stage (after editing hafpipe's code).")
def wadham_command(directory, out_dir, json_path, config, overrides, close_px, runs_dir, force):
    """F and planes of hafpipe run against matches made by hand (Wadham College).

    Runs the pipeline (uncalibrated, through segment) on every pair 1 → k
    with a corrPnts<k>.mat, then scores the run's F (Sampson distance of the
    hand-made matches, beside an F fitted to them) and its planes (share of
    hand-made matches one plane explains). A sanity check of the two stages.
    Writes wadham.md, wadham.csv and wadham.json into --out.

    DIRECTORY holds the views 001.* … and corrPnts<k>.mat (im_pos1, im_pos2:
    N×2 at half resolution), as the authors publish them.

    \b
    Example (in make eval):
      hafpipe eval wadham ../shared/data/vgg/wadham_college --out docs/results --json docs/results/wadham.json
    """
    from ..eval import wadham

    paths = wadham.run(directory, out_dir, preset=config, overrides=overrides,
                       close_px=close_px, json_path=json_path, runs_dir=runs_dir, force=force,
                       progress=reporter())
    click.echo(f"wrote {paths['md']}")


# --------------------------------------------------------------------------
# planes
# --------------------------------------------------------------------------
def _planes_default(name: str):
    from ..eval.planes import PlanesConfig

    return getattr(PlanesConfig, name)


@eval_group.command("planes")
@report_options("Write the JSON here [default: OUT/planes.json].")
@config_option
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override a config option of the runs (repeatable), as `hafpipe run --set`.")
@click.option("--methods", type=NameList(), default=None,
              help="Comma-separated estimate methods of the runs (estimate.methods) "
                   "[default: the config's].")
@click.option("--pairs", type=click.IntRange(min=1), default=None,
              help="Evaluate only the first N consecutive pairs.")
@click.option("--runs", "runs_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Folder of the run folders, one <a>-<b> per pair "
                                 "[default: OUT/cache/planes-NAME].")
@click.option("--force", is_flag=True, help="Redo every stage of every run (after editing "
                                            "hafpipe's code).")
@click.option("--render", is_flag=True, help="Also draw the pictures (render/ in each run "
                                             "folder: normals.png shows the planes at a glance).")
@click.option("--min-points", type=click.IntRange(min=3),
              default=_planes_default("min_points"), show_default=True,
              help="3D points a ground-truth plane needs to be scored.")
@click.option("--support-px", type=click.FloatRange(min=0, min_open=True),
              default=_planes_default("support_px"), show_default=True,
              help="Transfer error under a ground-truth H of a match supporting that plane (px).")
@click.option("--region-margin", "region_margin_px", type=click.FloatRange(min=0),
              default=_planes_default("region_margin_px"), show_default=True,
              help="Dilation of a ground-truth plane's projected region in image 1 (px).")
def planes_command(directory, out_dir, json_path, config, overrides, methods, pairs, runs_dir,
                   force, render, min_points, support_px, region_margin_px):
    """The main job end to end: `hafpipe run` on every consecutive calibrated
    pair of a VGG sequence, its planes and normals against the 3D points' planes.

    Each pair <a>-<b> runs in its own run folder under --runs (a rerun skips
    what is up to date). Ground-truth planes: sequential RANSAC on the 3D
    points (threshold 0.03 × the scene scale), scored with ≥ --min-points
    points; per pair their points seen in both views. A found plane is on a
    ground-truth plane when most of its inliers support it (within
    --support-px of the plane's ground-truth H, inside its projected region
    + --region-margin); reports per ground-truth plane and pair: found, the
    normal's error in the camera-1 frame, the coverage of its corners by the
    found plane's mesh; and every spurious plane (split, mixture, off-plane).
    Writes planes.md, planes.csv and planes.json into --out.

    DIRECTORY is one calibrated sequence in the VGG layout (images, .P
    cameras, corners, nview-corners, p3d; see `hafpipe eval vgg --help` and
    docs/formats.md, "Data sets").

    \b
    Examples:
      hafpipe eval planes ../shared/data/vgg/model_house --out docs/results --json docs/results/planes.json
      hafpipe eval planes ../shared/data/vgg/model_house --config fast --pairs 1 --render --out /tmp/eval
    """
    from ..eval import planes

    cfg = planes.PlanesConfig(preset=config, overrides=tuple(overrides), pairs=pairs,
                              render=render, min_points=min_points, support_px=support_px,
                              region_margin_px=region_margin_px)
    paths = planes.run(directory, out_dir, methods=methods, config=cfg, json_path=json_path,
                       runs_dir=runs_dir, force=force, progress=reporter())
    click.echo(f"wrote {paths['md']}")


# --------------------------------------------------------------------------
# evd
# --------------------------------------------------------------------------
@eval_group.command("evd")
@report_options("Write the JSON here [default: OUT/evd.json].")
@config_option
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override a config option of the runs (repeatable), as `hafpipe run --set`.")
@click.option("--pairs", type=NameList(), default=None, help="Comma-separated subset of pairs.")
@click.option("--runs", "runs_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Keep the run folders here, one per pair, and reuse them "
                                 "(up-to-date stages are skipped) [default: a temporary "
                                 "folder, removed afterwards].")
@click.option("--no-baseline", "no_baseline", is_flag=True,
              help="Skip the OpenCV ASIFT + MAGSAC peer.")
def evd_command(directory, out_dir, json_path, config, overrides, pairs, runs_dir,
                no_baseline):
    """Wide baseline: `hafpipe run` on the extreme-view EVD pairs, OpenCV's own
    ASIFT + FLANN 0.8 + USAC_MAGSAC beside it in the same run.

    Per pair: solved (mean error ≤ 5 px on the verified correspondences) or
    not, the error of hafpipe's H — the largest plane's, from the method the
    normals stage uses (haf, ha, 3pt, magsac, opencv: the first present) —,
    the time; the same for the baseline. A run that finds no plane counts as
    unsolved. Writes evd.md, evd.csv and evd.json into --out.

    DIRECTORY holds, per pair, <pair>A.*, <pair>B.* and <pair>_pts.txt (9
    columns: x1 y1 x2 y2 s1 s2 detector descriptor label, label 1 =
    verified): one folder per pair, or side by side. See docs/formats.md,
    "Data sets".

    \b
    Examples:
      hafpipe eval evd ../shared/data/evd --out docs/results --json docs/results/evd.json
      hafpipe eval evd ../shared/data/evd --pairs adam,face --runs /tmp/evd-runs --out /tmp/eval
    """
    from ..eval import evd

    cfg = evd.EVDConfig(preset=config, overrides=tuple(overrides),
                        pairs=tuple(pairs) if pairs else None, baseline=not no_baseline)
    paths = evd.run(directory, out_dir, config=cfg, json_path=json_path, runs_dir=runs_dir,
                    progress=reporter())
    click.echo(f"wrote {paths['md']}")
