"""Reports of evaluations and benchmarks: markdown, long-format CSV and JSON, machine info.

Files are written atomically.
Every ``hafpipe eval …`` command ends with :func:`write_report`; the small
formatting helpers keep the tables of all evaluations alike, and
:func:`median_times` / :func:`check_methods` are shared by their summaries
and argument checks.
"""
from __future__ import annotations

import csv
import io
import math
import os
import platform
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .errors import InputError
from .io.atomic import write_json_atomic, write_text_atomic

__all__ = ["write_report", "csv_text", "markdown_table", "fmt", "json_safe", "run_header",
           "median_times", "check_methods", "cpu_model", "records_table", "key_value_table",
           "host_summary", "load_summary", "code_state"]


def fmt(value, digits: int = 3, *, inf: str = "∞", text: bool = False) -> str:
    """A number for a table: fixed ``digits`` decimals, "—" for None/NaN.

    Parameters
    ----------
    value : number, or None.
    digits : decimals.
    inf : the text of ±inf (the benchmarks use "—", as for NaN).
    text : if True, a value that is not a number is written with ``str``
        (else it raises, as ``float`` does).
    """
    if value is None:
        return "—"
    try:
        value = float(value)
    except (TypeError, ValueError):
        if not text:
            raise
        return str(value)
    if math.isnan(value):
        return "—"
    if math.isinf(value):
        return inf
    return f"{value:.{digits}f}"


def markdown_table(header, rows, align=None) -> str:
    """A GitHub markdown table.

    Parameters
    ----------
    header : sequence of str, the column titles.
    rows : sequence of sequences of cells (converted with ``str``).
    align : str of ``l``/``r`` per column, optional (default: first column
        left, the others right).
    """
    header = [str(h) for h in header]
    align = align or "l" + "r" * (len(header) - 1)
    rule = ["---" if a == "l" else "---:" for a in align]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(rule) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def csv_text(rows, columns=None, *, float_format=repr, formats=None, nan: str | None = "",
             inf: str | None = None, float_types=(float,), quote: bool = True,
             comma: str = ",", lineterminator: str = "\n") -> str:
    """Long-format CSV of rows (the defaults are the evaluations' CSV files).

    Parameters
    ----------
    rows : list of dicts, or of sequences of cells in the order of ``columns``.
    columns : the column names; default: the dicts' keys in first-seen order.
        With ``columns``, a dict's missing keys give empty cells and extra
        keys raise ``ValueError``.
    float_format : how a float is written: a format string such as
        ``"{:.6g}"`` or a function (default ``repr``).
    formats : column name → format string or function, applied to every
        value of that column but None, instead of ``float_format``/``str``.
    nan, inf : the text of a NaN, of ±inf; None: write it like any float.
    float_types : the types written as floats (default ``float``, which
        includes ``np.float64``; e.g. ``(float, np.floating)`` for all NumPy floats).
    quote : True: quote cells as the ``csv`` module does; False: write
        cells as they are (their commas replaced by ``comma``).
    comma : with ``quote=False``, what a comma inside a cell becomes.
    lineterminator : the end of each line.

    None is always an empty cell; other values are written with ``str``.
    """
    formats = formats or {}
    if columns is None:
        columns = []
        for r in rows:
            columns += [k for k in r if k not in columns]
    columns = list(columns)
    cell_rows = []
    for r in rows:
        if hasattr(r, "keys"):
            extra = [k for k in r if k not in columns]
            if extra:
                raise ValueError(f"dict contains fields not in columns: {extra}")
            r = [r.get(k) for k in columns]
        cell_rows.append([_csv_cell(v, formats.get(k, float_format), k in formats, nan, inf,
                                    float_types) for k, v in zip(columns, r)])
    if not quote:
        lines = [",".join(columns)]
        lines += [",".join(c.replace(",", comma) for c in r) for r in cell_rows]
        return "".join(line + lineterminator for line in lines)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator=lineterminator)
    w.writerow(columns)
    w.writerows(cell_rows)
    return buf.getvalue()


def _csv_cell(v, form, every: bool, nan, inf, float_types) -> str:
    """One CSV cell; ``form`` applies to floats, or to any value when ``every``."""
    if v is None:
        return ""
    if isinstance(v, float_types):
        if nan is not None and math.isnan(v):
            return nan
        if inf is not None and math.isinf(v):
            return inf
    elif not every:
        return str(v)
    return form.format(v) if isinstance(form, str) else str(form(v))


def json_safe(obj):
    """``obj`` with NaN/inf floats replaced by None (JSON has no such numbers)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def median_times(samples, methods, reference: str = "opencv") -> dict:
    """method → (median seconds, median over groups of its time / the reference's).

    ``samples``: (method, group, seconds) triples, a group being the data one
    estimate ran on (a pair, a plane); a method's time on a group is the
    median of its samples there. Methods without samples are left out; the
    ratio is NaN where no group has a positive reference time.
    """
    by: dict = {}
    for method, group, seconds in samples:
        by.setdefault((method, group), []).append(seconds)
    med = {key: np.median(v) for key, v in by.items()}
    out = {}
    for m in methods:
        times = [t for (mm, _), ts in by.items() if mm == m for t in ts]
        ratios = [med[m, g] / med[reference, g] for (mm, g) in by
                  if mm == m and (reference, g) in by and med[reference, g] > 0]
        if times:
            out[m] = (float(np.median(times)), float(np.median(ratios)) if ratios else math.nan)
    return out


def check_methods(methods, known, default=None) -> list:
    """``methods`` without repeats (None: ``default``, else all of ``known``).

    Raises
    ------
    InputError
        An unknown name, or no method at all.
    """
    wanted = list(known if default is None else default) if methods is None \
        else list(dict.fromkeys(methods))
    unknown = [m for m in wanted if m not in known]
    if unknown or not wanted:
        raise InputError(f"unknown method(s) {', '.join(unknown) or '(none)'} "
                         f"(known: {', '.join(known)})")
    return wanted


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return cpu


def run_header(command: str) -> str:
    """Markdown lines stating the command, the date (UTC) and the machine."""
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return (f"Command: `{command}`\n\n"
            f"Run: {now} on {platform.machine()} with {os.cpu_count()} cores "
            f"(Python {platform.python_version()}).\n")


def write_report(out_dir, name: str, markdown: str, rows_for_csv, json_obj=None,
                 json_path=None) -> dict[str, Path]:
    """Write ``<out_dir>/<name>.md`` and ``<name>.csv``, and the JSON, atomically.

    Parameters
    ----------
    out_dir : folder (created if missing).
    name : base name of the files, e.g. ``"vgg"``.
    markdown : the report text.
    rows_for_csv : list of dicts, one per measurement (long format).
    json_obj : JSON-ready object, optional; NaN/inf become null.
    json_path : where to write it (default ``<out_dir>/<name>.json``).

    Returns
    -------
    dict with the paths written under ``"md"``, ``"csv"`` and ``"json"``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": write_text_atomic(out / f"{name}.md", markdown),
             "csv": write_text_atomic(out / f"{name}.csv", csv_text(rows_for_csv))}
    if json_obj is not None:
        jp = Path(json_path) if json_path is not None else out / f"{name}.json"
        if jp.parent != Path(""):
            jp.parent.mkdir(parents=True, exist_ok=True)
        paths["json"] = write_json_atomic(jp, json_safe(json_obj))
    return paths


# -- helpers of the benchmarks (``hafpipe bench …``) ----------------------------------

def records_table(rows, fmt: str = "{:.4g}") -> str:
    """A markdown table of dicts with the same keys (columns from the first row).

    Floats are formatted with ``fmt``, everything else with ``str``; no
    rows give an empty string.
    """
    if not rows:
        return ""
    keys = list(rows[0])
    out = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        out.append("| " + " | ".join(fmt.format(v) if isinstance(v, float) else str(v)
                                     for v in r.values()) + " |")
    return "\n".join(out) + "\n"


def key_value_table(rows, header=("quantity", "value")) -> str:
    """A two-column markdown table of (name, value text) pairs, names padded to one width."""
    width = max([len(header[0])] + [len(k) for k, _ in rows])
    lines = [f"| {header[0]:<{width}} | {header[1]} |",
             f"|{'-' * (width + 2)}|{'-' * (len(header[1]) + 2)}|"]
    lines += [f"| {k:<{width}} | {v} |" for k, v in rows]
    return "\n".join(lines)


def host_summary() -> str:
    """Host name, CPU model, cores, Python version and system, for a report."""
    return (f"{platform.node() or 'unknown host'} ({cpu_model()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}, {platform.system()})")


def load_summary() -> str:
    """CPU model, logical CPUs, the current load average and the system, for a report."""
    load = ""
    if hasattr(os, "getloadavg"):
        load = f", load average {os.getloadavg()[0]:.1f} at start"
    return (f"{cpu_model()}, {os.cpu_count()} logical CPUs{load}; "
            f"{platform.system()} {platform.release()}")


def code_state(project_root) -> str:
    """hafpipe's version and git commit, with uncommitted changes named (best effort).

    Only read-only git commands are run in ``project_root`` (``rev-parse``,
    ``diff-index``, ``ls-files``); without git, the version alone.
    """
    import subprocess

    from . import __version__

    def git(*args):
        return subprocess.run(["git", "-C", str(project_root), *args], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()

    try:
        head = git("rev-parse", "--short", "HEAD")
        changed = [f for f in git("diff-index", "--name-only", "HEAD", "--").splitlines()
                   if f.startswith("hafpipe/")]
        untracked = [f for f in git("ls-files", "--others", "--exclude-standard",
                                    "hafpipe").splitlines()]
    except (OSError, subprocess.SubprocessError):
        return f"hafpipe {__version__}"
    dirty = changed + untracked
    extra = f" + uncommitted changes to {', '.join(sorted(dirty))}" if dirty else ""
    return f"hafpipe {__version__}, git {head}{extra}"
