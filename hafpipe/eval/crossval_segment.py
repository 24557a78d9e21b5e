"""``hafpipe eval crossval`` for the segmentation: a ``segment.*`` option chosen
on some sequences or data sets, scored on the others.

The multi-plane evaluations run once per candidate value of one option of
the ``[segment]`` section, on the same data and seeds:

* ``adelaide`` (``eval adelaide``, AdelaideRMF): the misclassification (%)
  of the default method (``ha``) per sequence, the mean over the seeds. The
  option must be one of :class:`~hafpipe.eval.adelaide_segment.AdelaideOptions`
  of the same name (``spatial_weight``, ``spatial_neighbours``,
  ``min_coherence``, ``merge_min_mixing``, ``merge_label_cost``): the
  evaluation keeps its own thresholds (4 px search, 10 px assignment, the
  literature's), the option's value is the only change.
* ``planes`` (``eval planes``, a calibrated VGG sequence): ``hafpipe run``
  on every consecutive pair with ``--set segment.KEY=VALUE`` (the run
  folders are shared, so only the segment stage and those after it run
  again); a pair's error is its number of *target misses*: ground-truth
  planes not found or found with a normal more than 2° off, plus spurious
  planes (0 = the issue's target met on the pair).

Figures, per data set (lower is better for both):

* **in-sample** — the value of lowest mean over all its items (sequences or
  pairs), and that mean;
* **leave one item out** — each item scored with the value chosen on the
  data set's other items; the mean (and the worst item) of those is the
  out-of-sample figure to set beside the in-sample one;
* **leave one data set out** (with two or more data sets) — the value chosen
  on the other data sets (by their means; with several, the mean of their
  ranks), scored on the held-out one.

Ties go to the value listed first: list the current default first.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .. import report
from .crossval import _key, _mean

__all__ = ["SEGMENT_KINDS", "SegmentCrossvalResult", "evaluate", "summary", "markdown",
           "csv_rows", "json_summary", "run"]

#: The data-set kinds of this cross-validation.
SEGMENT_KINDS = ("adelaide", "planes")


@dataclass
class SegmentCrossvalResult:
    """Everything measured: ``errors[value][dataset][item]`` (see the module docstring)."""

    command: str
    option: str
    values: list
    default: object
    datasets: dict            # name → kind
    seeds: int
    errors: dict = field(default_factory=dict)
    seconds: float = 0.0


def _adelaide_errors(option_key, values, folder, seeds, progress):
    """value → sequence → misclassification (%) of ``ha``."""
    from ..datasets.adelaide import find_sequences, read_sequence
    from ..metrics import misclassification
    from .adelaide_segment import DEFAULT_METHOD, AdelaideOptions, segment, sequence_affines

    _check_adelaide_option(option_key)
    out = {_key(v): {} for v in values}
    for seq in find_sequences(folder):
        m, g1, g2 = read_sequence(seq)
        if g1 is None:
            raise InputError(f"{seq.name}: no images (the HA method's ACs need them)")
        acs = sequence_affines(g1, g2, m.x1, m.x2)
        for v in values:
            opts = dataclasses.replace(AdelaideOptions(), **{option_key: v})
            errs = [misclassification(m.labels, segment(m.x1, m.x2, acs, DEFAULT_METHOD, opts,
                                                        s).labels) for s in range(seeds)]
            out[_key(v)][seq.name] = 100.0 * float(np.mean(errs))
        if progress is not None:
            progress(f"{seq.name}: " + ", ".join(
                f"{v} {out[_key(v)][seq.name]:.2f} %" for v in values))
    return out


def _check_adelaide_option(option_key):
    from .adelaide_segment import AdelaideOptions

    if option_key not in {f.name for f in dataclasses.fields(AdelaideOptions)}:
        raise InputError(f"segment.{option_key} is not a setting of eval adelaide "
                         "(cross-validate spatial_weight, spatial_neighbours, min_coherence, "
                         "merge_min_mixing or merge_label_cost on it)")


def _planes_errors(option, values, folder, preset, runs_dir, progress):
    """value → pair → target misses (module docstring)."""
    from . import planes
    from .crossval import _toml_value

    out = {}
    for v in values:
        cfg = planes.PlanesConfig(preset=preset, overrides=(f"{option}={_toml_value(v)}",))
        res = planes.evaluate(folder, None, cfg, runs_dir=runs_dir)
        misses = {r.pair: 0 for r in res.runs}
        for r in res.per_plane:
            e = r.get("normal_error_deg")
            ok = r["found"] and e is not None and math.isfinite(e) and e <= cfg.target_deg
            misses[r["pair"]] = misses.get(r["pair"], 0) + (not ok)
        for r in res.spurious:
            misses[r["pair"]] = misses.get(r["pair"], 0) + 1
        out[_key(v)] = {p: float(n) for p, n in misses.items()}
        if progress is not None:
            progress(f"{Path(folder).name}, {option} = {v}: {sum(misses.values()):g} misses")
    return out


def evaluate(option: str, values, datasets: dict, *, seeds: int = 3, preset=None,
             out_dir="docs/results", command: str = "", progress=None) -> SegmentCrossvalResult:
    """Run the segmentation evaluations once per value of ``option``.

    Parameters
    ----------
    option : ``segment.KEY`` of :data:`hafpipe.config.DEFAULTS`.
    values : the candidate values (at least 2; the first wins ties).
    datasets : name → (kind, folder), kind in :data:`SEGMENT_KINDS`.
    seeds : AdelaideRMF seeds 0 … seeds−1 (the pipeline runs use its own seed).
    preset : pipeline config preset of the ``planes`` runs.
    out_dir : the ``planes`` run folders are ``<out_dir>/cache/planes-<name>``
        (those of ``eval planes``).
    command, progress : for the report; ``progress(message)``.
    """
    from .crossval import _check_datasets, _check_values, _parse_option

    section, key, default = _parse_option(option)
    if section != "segment":
        raise InputError(f"the segmentation data sets cross-validate [segment] options, "
                         f"not {option}")
    values = _check_values(option, values, preset)
    _check_datasets(datasets, SEGMENT_KINDS, "--adelaide DIR, --planes DIR")
    if any(kind == "adelaide" for kind, _ in datasets.values()):
        _check_adelaide_option(key)
    result = SegmentCrossvalResult(command=command, option=option, values=values,
                                   default=default,
                                   datasets={n: k for n, (k, _) in datasets.items()},
                                   seeds=int(seeds))
    result.errors = {_key(v): {} for v in values}
    t0 = time.perf_counter()
    for name, (kind, folder) in datasets.items():
        if kind == "adelaide":
            errs = _adelaide_errors(key, values, folder, int(seeds), progress)
        else:                               # "planes" (kinds checked above)
            errs = _planes_errors(option, values, folder, preset,
                                  Path(out_dir) / "cache" / f"planes-{Path(folder).name}",
                                  progress)
        for v in values:
            result.errors[_key(v)][name] = errs[_key(v)]
    result.seconds = time.perf_counter() - t0
    return result


def _choose(values, score):
    """As :func:`hafpipe.eval.crossval._choose`, but a value must beat the best
    by more than 1e-12: means of the same integers summed in another order
    differ in the last bits, and such a tie keeps the earlier value."""
    best, best_s = values[0], math.inf
    for v in values:
        s = score(v)
        if math.isfinite(s) and s < best_s - 1e-12:
            best, best_s = v, s
    return best


def summary(result: SegmentCrossvalResult) -> dict:
    """Per data set: the mean per value, in-sample, leave-one-item-out, leave-one-data-set-out."""
    vals, E = result.values, result.errors
    out = {}
    for ds in result.datasets:
        items = list(E[_key(vals[0])][ds])
        mean = {_key(v): _mean(E[_key(v)][ds].values()) for v in vals}
        worst = {_key(v): max(E[_key(v)][ds].values(), default=math.nan) for v in vals}
        chosen = _choose(vals, lambda v: mean[_key(v)])
        held, picks = {}, {}
        for it in items:
            pick = _choose(vals, lambda v: _mean(e for i, e in E[_key(v)][ds].items()
                                                 if i != it))
            picks[it] = pick
            held[it] = E[_key(pick)][ds][it]
        lodo = None
        others = [d for d in result.datasets if d != ds]
        if others:
            def rank_score(v):
                ranks = []
                for d in others:
                    order = sorted(vals, key=lambda u: (_mean(E[_key(u)][d].values()),
                                                        vals.index(u)))
                    ranks.append(order.index(v))
                return float(np.mean(ranks))
            pick = _choose(vals, rank_score)
            lodo = {"chosen": pick, "mean": mean[_key(pick)], "worst": worst[_key(pick)]}
        out[ds] = {"kind": result.datasets[ds], "mean": mean, "worst": worst,
                   "in_sample": {"chosen": chosen, "mean": mean[_key(chosen)],
                                 "worst": worst[_key(chosen)]},
                   "default": {"value": result.default, "mean": mean.get(_key(result.default)),
                               "worst": worst.get(_key(result.default))},
                   "leave_one_out": {"mean": _mean(held.values()),
                                     "worst": max(held.values(), default=math.nan),
                                     "chosen": picks, "errors": held},
                   "leave_one_dataset_out": lodo}
    return out


_UNITS = {"adelaide": "misclassification (%) of ha", "planes": "target misses per pair"}


def markdown(result: SegmentCrossvalResult) -> str:
    """The report: per data set the value table and the in-/out-of-sample figures."""
    f = report.fmt
    s = summary(result)
    lines = [f"# Cross-validation of `{result.option}` (segmentation)\n",
             report.run_header(result.command),
             f"Candidates: {', '.join(f'`{v}`' for v in result.values)} (default "
             f"`{result.default}`). Data: " + ", ".join(
                 f"{n} ({k}: {_UNITS[k]})" for n, k in result.datasets.items())
             + f"; AdelaideRMF with {result.seeds} seed(s). Lower is better. Protocol: the "
             "docstring of `hafpipe/eval/crossval_segment.py`.\n"]
    for ds, r in s.items():
        lines.append(f"\n## {ds} ({_UNITS[r['kind']]})\n")
        rows = [[f"`{v}`" + (" (default)" if _key(v) == _key(result.default) else ""),
                 f(r["mean"][_key(v)], 2), f(r["worst"][_key(v)], 2)] for v in result.values]
        lines.append(report.markdown_table([result.option, "mean", "worst item"], rows))
        ins, loo = r["in_sample"], r["leave_one_out"]
        lines.append(f"\nIn-sample (chosen on every item): `{ins['chosen']}`, mean "
                     f"{f(ins['mean'], 2)}, worst {f(ins['worst'], 2)}. **Leave one item out** "
                     f"(each scored with the value chosen on the others): mean "
                     f"**{f(loo['mean'], 2)}**, worst **{f(loo['worst'], 2)}**.\n")
        lines.append(report.markdown_table(
            ["held-out item", "chosen on the others", "its error"],
            [[it, f"`{loo['chosen'][it]}`", f(e, 2)] for it, e in loo["errors"].items()]))
        if r["leave_one_dataset_out"]:
            d = r["leave_one_dataset_out"]
            lines.append(f"\nLeave this data set out (value chosen on the others): "
                         f"`{d['chosen']}`, mean {f(d['mean'], 2)}, worst {f(d['worst'], 2)}.\n")
    return "\n".join(lines) + "\n"


def csv_rows(result: SegmentCrossvalResult) -> list[dict]:
    """One row per value, data set and item."""
    return [{"value": v, "dataset": ds, "item": it, "error": e}
            for v, by_ds in result.errors.items() for ds, by_it in by_ds.items()
            for it, e in by_it.items()]


def json_summary(result: SegmentCrossvalResult) -> dict:
    """The JSON document: the setting, every item's error and :func:`summary`."""
    return {"command": result.command, "option": result.option, "values": result.values,
            "default": result.default, "datasets": result.datasets, "seeds": result.seeds,
            "summary": summary(result), "per_item": result.errors, "seconds": result.seconds}


def command_line(option, values, datasets, seeds, preset, out_dir) -> str:
    """The ``hafpipe eval crossval`` command equivalent to the parameters."""
    parts = ["hafpipe eval crossval", "--option", option,
             "--values", ",".join(str(v) for v in values)]
    for _, (kind, folder) in datasets.items():
        parts += [f"--{kind}", str(folder)]
    parts += ["--seeds", str(seeds)]
    if preset:
        parts += ["--config", str(preset)]
    parts += ["--out", str(out_dir)]
    return " ".join(parts)


def run(option, values, datasets: dict, *, seeds=3, preset=None, out_dir="docs/results",
        json_path=None, progress=None) -> dict:
    """Evaluate and write ``crossval-<option>.md``, ``.csv`` and ``.json`` into ``out_dir``."""
    cmd = command_line(option, values, datasets, seeds, preset, out_dir)
    result = evaluate(option, values, datasets, seeds=seeds, preset=preset, out_dir=out_dir,
                      command=cmd, progress=progress)
    return report.write_report(Path(out_dir), f"crossval-{option}", markdown(result),
                               csv_rows(result), json_summary(result), json_path)
