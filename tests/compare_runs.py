"""Compare two run folders: every file byte-identical, apart from timing fields.

    python tests/compare_runs.py OLD_DIR NEW_DIR

prints the files that differ only in timing fields (``seconds``,
``stage_seconds``, ``wall_seconds``; in ``.npz`` the ``seconds`` member; in
``.hafpipe-manifest.json`` the checksums, which cover them; in ``report.html``
the table cells of class ``t``: stage times and per-method milliseconds) and
one ``DIFF`` line per real difference (a file only on one side, other bytes,
other JSON content or key order, other ``.npz`` members); exits 1 if any.
The redesign's acceptance test: the demo before and after.
"""
from __future__ import annotations

import io
import json
import re
import sys
import zipfile
from pathlib import Path

TIMING = {"seconds", "stage_seconds", "wall_seconds"}

#: The run folder's record: its checksums cover the timing fields of the
#: stage files, so they are compared without them (the files themselves are).
MANIFEST = ".hafpipe-manifest.json"


def strip_manifest(obj):
    """The manifest without the sha256 of each file."""
    return {**obj, "stages": {k: {f: v for f, v in e.items() if f != "files"}
                              for k, e in obj.get("stages", {}).items()}}


def strip(obj):
    """``obj`` without its timing keys (recursively)."""
    if isinstance(obj, dict):
        return {k: strip(v) for k, v in obj.items() if k not in TIMING}
    if isinstance(obj, list):
        return [strip(v) for v in obj]
    return obj


def strip_html(data: bytes) -> str:
    """A report page with the content of its timing cells (class ``t``) blanked."""
    return re.sub(r'(<td class="[^"]*\bt\b[^"]*">).*?</td>', r"\1</td>", data.decode())


def cmp(a, b, quiet=False):
    """The real differences between run folders ``a`` and ``b`` (list of str)."""
    problems = []
    fa = {p.relative_to(a) for p in a.rglob("*") if p.is_file()}
    fb = {p.relative_to(b) for p in b.rglob("*") if p.is_file()}
    for p in sorted(fa ^ fb):
        problems.append(f"only in {'A' if p in fa else 'B'}: {p}")
    for p in sorted(fa & fb):
        ba, bb = (a / p).read_bytes(), (b / p).read_bytes()
        if ba == bb:
            continue
        if p.suffix == ".json":
            ja, jb = json.loads(ba), json.loads(bb)
            if p.name == MANIFEST:
                ja, jb = strip_manifest(ja), strip_manifest(jb)
            if strip(ja) != strip(jb):
                problems.append(f"{p}: JSON differs beyond timing")
                continue
            # same content apart from timing: key order must match too
            if list(ja) != list(jb):
                problems.append(f"{p}: key order differs")
            if not quiet:
                print(f"{p}: differs in timing fields only")
        elif p.suffix == ".html":
            if strip_html(ba) != strip_html(bb):
                problems.append(f"{p}: page differs beyond timing")
            elif not quiet:
                print(f"{p}: differs in timing cells only")
        elif p.suffix == ".npz":
            za, zb = zipfile.ZipFile(io.BytesIO(ba)), zipfile.ZipFile(io.BytesIO(bb))
            na, nb = za.namelist(), zb.namelist()
            if na != nb:
                problems.append(f"{p}: members differ {na} vs {nb}")
                continue
            diff = [n for n in na if za.read(n) != zb.read(n)]
            if set(diff) - {"seconds.npy"}:
                problems.append(f"{p}: members differ: {diff}")
            else:
                if not quiet:
                    print(f"{p}: differs in seconds only")
        else:
            problems.append(f"{p}: bytes differ")
    return problems


if __name__ == "__main__":
    probs = cmp(Path(sys.argv[1]), Path(sys.argv[2]))
    for x in probs:
        print("DIFF", x)
    print("IDENTICAL (apart from timing)" if not probs else f"{len(probs)} problems")
    sys.exit(1 if probs else 0)
