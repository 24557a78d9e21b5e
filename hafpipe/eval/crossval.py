"""``hafpipe eval crossval`` — choose an option's value on some data, score it on the rest.

A default tuned on the data it is scored on looks better than it is. This
evaluation runs the single-plane evaluations (``eval homogr``: annotated
points; ``eval oxford``: a dense grid of the overlap) once per candidate
value of one configuration option (``section.key``, e.g.
``estimate.magsac_cutoff``) on the same cached matches and seeds, and
reports, per method:

* **in-sample** — the value with the lowest mean error over all pairs, and
  that error: what a default tuned on everything claims;
* **leave one data set out** — for each data set D, the value chosen on the
  other data sets (the mean of their per-data-set means, so that a large
  data set does not outvote a small one), and its mean error on D, beside
  the best value on D itself (the oracle) and the current default's;
* **leave one pair out** — for each pair, the value chosen on every other
  pair (the mean of the per-data-set means, as above), and its error on
  the held-out pair; the mean of those is the out-of-sample figure to set
  beside the in-sample one.

A failed estimate has an infinite error (as in ``eval homogr``): a value
that fails on any pair of a data set cannot be chosen on it. Ties go to the
value listed first. Only options that leave the matches alone are cheap:
every ``[estimate]`` option reuses the matches and refined ACs cached by the
evaluations (``<out>/cache/homogr``, ``<out>/cache/oxford``); a ``[match]``
option matches every pair again per value.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .. import report
from . import homogr, homogr_report, oxford

__all__ = ["DATASET_KINDS", "CrossvalResult", "parse_values", "evaluate", "summary",
           "json_summary", "markdown", "csv_rows", "command_line", "run"]

#: The evaluations a data set can be given to (kind → module); its matches
#: are cached in ``<out>/cache/<kind>``, as the evaluation's own are.
DATASET_KINDS = {"homogr": homogr, "oxford": oxford}


@dataclass
class CrossvalResult:
    """Everything measured; see the module docstring for the figures."""

    command: str
    option: str
    values: list
    default: object
    methods: list
    datasets: dict            # name → kind
    seeds: int
    errors: dict = field(default_factory=dict)    # method → value → dataset → pair → error
    seconds: float = 0.0


def _parse_option(option: str):
    section, _, key = str(option).partition(".")
    if not section or not key:
        raise InputError(f"option must be SECTION.KEY (e.g. estimate.magsac_cutoff), "
                         f"got {option!r}")
    from ..config import DEFAULTS

    if section not in DEFAULTS or key not in DEFAULTS[section]:
        raise InputError(f"unknown option {option!r} (see docs/config.md)")
    return section, key, DEFAULTS[section][key]


def _pairs(kind: str, folder):
    if kind == "oxford":
        return oxford.items(folder)
    from ..datasets.homogr import find_pairs

    return find_pairs(folder)


def _key(v) -> str:
    """A value's name in the tables and the JSON (``5.0``, ``msac``)."""
    return str(v)


def parse_values(option: str, text: str) -> list:
    """Comma-separated candidate values of ``option``, each read as a TOML value
    (else a plain string); integers become floats where the default is a float."""
    import tomllib

    _, _, default = _parse_option(option)
    out = []
    for item in (t.strip() for t in str(text).split(",")):
        if not item:
            continue
        try:
            v = tomllib.loads(f"v = {item}")["v"]
        except tomllib.TOMLDecodeError:
            v = item
        if isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        out.append(v)
    return out


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    return _key(v)


def evaluate(option: str, values, datasets: dict, methods, *, seeds: int = 1, preset=None,
             out_dir="docs/results", command: str = "", progress=None,
             correspondences=None) -> CrossvalResult:
    """Run the evaluations once per value of ``option`` and collect every pair's error.

    Parameters
    ----------
    option : ``section.key`` of :data:`hafpipe.config.DEFAULTS`.
    values : the candidate values (at least 2), each checked like a config
        value (:func:`hafpipe.config.load_config`).
    datasets : name → (kind, folder), kind a key of :data:`DATASET_KINDS`.
    methods : method names of the single-plane evaluations
        (:func:`hafpipe.eval.homogr_methods.method_names`).
    seeds, preset : as for ``eval homogr``.
    out_dir : the caches are ``<out_dir>/cache/<kind>`` (shared with the
        evaluations themselves).
    command : the command line for the report.
    progress : optional ``progress(message)``.
    correspondences : optional ``f(pair) -> PairData`` replacing the matcher (tests).

    Returns
    -------
    CrossvalResult
    """
    section, key, default = _parse_option(option)
    values = _check_values(option, values, preset)
    _check_datasets(datasets, DATASET_KINDS, "--homogr DIR, --oxford DIR")
    methods = list(methods)
    result = CrossvalResult(command=command, option=option, values=values, default=default,
                            methods=methods, datasets={n: k for n, (k, _) in datasets.items()},
                            seeds=int(seeds))
    result.errors = {m: {_key(v): {} for v in values} for m in methods}
    t0 = time.perf_counter()
    for name, (kind, folder) in datasets.items():
        module = DATASET_KINDS[kind]
        found = _pairs(kind, folder)
        for v in values:
            cfg = homogr.HomogrConfig(preset=preset, seeds=seeds,
                                      overrides=(f"{option}={_toml_value(v)}",))
            res = module.evaluate(found, methods, cfg,
                                  cache_dir=Path(out_dir) / "cache" / kind,
                                  correspondences=correspondences)
            missing = [m for m in methods if m not in res.methods]
            if missing:
                raise InputError(f"methods not available: {', '.join(missing)} "
                                 f"({'; '.join(res.skipped.get(m, '') for m in missing)})")
            for m in methods:
                result.errors[m][_key(v)][name] = {
                    p["pair"]: homogr_report.pair_error(res, p["pair"], m) for p in res.pairs}
            if progress is not None:
                progress(f"{name}, {option} = {v}: " + ", ".join(
                    f"{m} {report.fmt(_mean(result.errors[m][_key(v)][name].values()), 2)}"
                    for m in methods))
    result.seconds = time.perf_counter() - t0
    return result


def _check_datasets(datasets: dict, kinds, flags: str) -> None:
    """InputError unless there is a data set and each is of one of ``kinds``
    (``flags``: the command-line options that give them, for the message)."""
    if not datasets:
        raise InputError(f"give at least one data set ({flags})")
    for name, (kind, _) in datasets.items():
        if kind not in kinds:
            raise InputError(f"data set {name!r}: unknown kind {kind!r} "
                             f"(one of {', '.join(kinds)})")


def _check_values(option: str, values, preset) -> list:
    """The candidate values as a list, each checked by loading the config
    with it (before any work); InputError unless at least two distinct ones."""
    from ..config import load_config

    values = list(values)
    if len(values) < 2 or len(set(map(_key, values))) != len(values):
        raise InputError(f"give at least two different values for {option}, got {values}")
    for v in values:
        load_config(preset, [f"{option}={_toml_value(v)}"])
    return values


def _mean(errs) -> float:
    errs = list(errs)
    return float(np.mean(errs)) if errs else math.nan


def _choose(values, score) -> object:
    """The value of lowest ``score(value)`` (first on ties; inf/NaN never below a finite)."""
    best, best_s = values[0], math.inf
    for v in values:
        s = score(v)
        if math.isfinite(s) and s < best_s:
            best, best_s = v, s
    return best


def _dataset_mean(errors_v: dict, exclude_set=None, exclude_pair=None) -> float:
    """Mean over data sets of their mean pair error, leaving out a data set or a pair."""
    means = []
    for ds, pairs in errors_v.items():
        if ds == exclude_set:
            continue
        errs = [e for p, e in pairs.items() if (ds, p) != exclude_pair]
        if errs:
            means.append(_mean(errs))
    return _mean(means)


def summary(result: CrossvalResult) -> dict:
    """Per method: the in-sample choice, leave-one-data-set-out and leave-one-pair-out."""
    out = {}
    vals = result.values
    for m in result.methods:
        E = {_key(v): result.errors[m][_key(v)] for v in vals}
        grid = {_key(v): {ds: _mean(E[_key(v)][ds].values()) for ds in result.datasets}
                for v in vals}
        overall = {_key(v): _dataset_mean(E[_key(v)]) for v in vals}
        chosen = _choose(vals, lambda v: overall[_key(v)])
        lodo = {}
        for ds in result.datasets:
            if len(result.datasets) < 2:
                break
            pick = _choose(vals, lambda v: _dataset_mean(E[_key(v)], exclude_set=ds))
            oracle = _choose(vals, lambda v: grid[_key(v)][ds])
            lodo[ds] = {"chosen": pick, "error_px": grid[_key(pick)][ds],
                        "oracle": oracle, "oracle_error_px": grid[_key(oracle)][ds],
                        "default_error_px": grid.get(_key(result.default), {}).get(ds)}
        held, picks = [], {}
        pairs = [(ds, p) for ds in result.datasets for p in E[_key(vals[0])][ds]]
        for ds, p in pairs:
            pick = _choose(vals, lambda v: _dataset_mean(E[_key(v)], exclude_pair=(ds, p)))
            picks[f"{ds}/{p}"] = pick
            held.append(E[_key(pick)][ds][p])
        out[m] = {
            "mean_error_px": grid, "overall_error_px": overall,
            "in_sample": {"chosen": chosen, "error_px": overall[_key(chosen)]},
            "default": {"value": result.default,
                        "error_px": overall.get(_key(result.default))},
            "leave_one_dataset_out": lodo,
            "leave_one_pair_out": {
                "error_px": _loo_mean(held, pairs, result.datasets),
                "chosen": picks}}
    return out


def _loo_mean(held, pairs, datasets) -> float:
    """The held-out errors averaged like the in-sample figure: per data set, then over them."""
    by = {ds: [e for (d, _), e in zip(pairs, held) if d == ds] for ds in datasets}
    return _mean(_mean(v) for v in by.values() if v)


def json_summary(result: CrossvalResult) -> dict:
    """The JSON document: the setting, every pair's error and :func:`summary`."""
    return {"command": result.command, "option": result.option, "values": result.values,
            "default": result.default, "datasets": result.datasets, "seeds": result.seeds,
            "methods": result.methods, "summary": summary(result),
            "per_pair": result.errors, "seconds": result.seconds}


def markdown(result: CrossvalResult) -> str:
    """The report: per method the value × data set table and the three choices."""
    f = report.fmt
    s = summary(result)
    names = list(result.datasets)
    lines = [f"# Cross-validation of `{result.option}`\n", report.run_header(result.command),
             f"Candidates: {', '.join(f'`{v}`' for v in result.values)} (default "
             f"`{result.default}`). Data: " + ", ".join(
                 f"{n} ({k})" for n, k in result.datasets.items())
             + f"; mean transfer error (px) of each pair's estimate, mean over "
             f"{result.seeds} seed(s); a data set's figure is the mean over its pairs, an "
             "overall figure the mean over the data sets. Protocol: the docstring of "
             "`hafpipe/eval/crossval.py`.\n"]
    for m in result.methods:
        r = s[m]
        lines.append(f"\n## `{m}`\n")
        rows = [[f"`{v}`" + (" (default)" if _key(v) == _key(result.default) else "")]
                + [f(r["mean_error_px"][_key(v)][ds], 3) for ds in names]
                + [f(r["overall_error_px"][_key(v)], 3)] for v in result.values]
        lines.append(report.markdown_table([result.option] + names + ["overall"], rows))
        ins, loo = r["in_sample"], r["leave_one_pair_out"]
        lines.append(f"\nIn-sample (chosen on every pair): `{ins['chosen']}`, "
                     f"{f(ins['error_px'], 3)} px. Leave one pair out (each pair scored "
                     f"with the value chosen on the others): **{f(loo['error_px'], 3)} px**. "
                     f"Default `{result.default}`: {f(r['default']['error_px'], 3)} px.\n")
        if r["leave_one_dataset_out"]:
            lines.append(report.markdown_table(
                ["held-out data set", "chosen on the others", "its error (px)",
                 "best on it (oracle)", "oracle error (px)", "default's error (px)"],
                [[ds, f"`{d['chosen']}`", f(d["error_px"], 3), f"`{d['oracle']}`",
                  f(d["oracle_error_px"], 3), f(d["default_error_px"], 3)]
                 for ds, d in r["leave_one_dataset_out"].items()]))
    return "\n".join(lines) + "\n"


def csv_rows(result: CrossvalResult) -> list[dict]:
    """One row per method, value, data set and pair."""
    return [{"method": m, "value": v, "dataset": ds, "pair": p, "mean_error_px": e}
            for m, by_v in result.errors.items() for v, by_ds in by_v.items()
            for ds, by_p in by_ds.items() for p, e in by_p.items()]


def command_line(option, values, datasets, methods, seeds, preset, out_dir) -> str:
    """The ``hafpipe eval crossval`` command equivalent to the parameters."""
    parts = ["hafpipe eval crossval", "--option", option,
             "--values", ",".join(str(v) for v in values)]
    for name, (kind, folder) in datasets.items():
        parts += [f"--{kind}", str(folder)]
    parts += ["--methods", ",".join(methods), "--seeds", str(seeds)]
    if preset:
        parts += ["--config", str(preset)]
    parts += ["--out", str(out_dir)]
    return " ".join(parts)


def run(option, values, datasets: dict, methods, *, seeds=1, preset=None,
        out_dir="docs/results", json_path=None, progress=None, correspondences=None) -> dict:
    """Evaluate and write ``crossval-<section>.<key>.md``, ``.csv`` and ``.json``.

    Parameters as in :func:`evaluate`; ``json_path`` default
    ``<out_dir>/crossval-<option>.json``.

    Returns
    -------
    dict of the paths written (``md``, ``csv``, ``json``).
    """
    cmd = command_line(option, values, datasets, methods, seeds, preset, out_dir)
    result = evaluate(option, values, datasets, methods, seeds=seeds, preset=preset,
                      out_dir=out_dir, command=cmd, progress=progress,
                      correspondences=correspondences)
    return report.write_report(Path(out_dir), f"crossval-{option}", markdown(result),
                               csv_rows(result), json_summary(result), json_path)
