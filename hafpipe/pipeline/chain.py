"""The one list of stages: name, code, output files, what each reads.

Everything that needs the stage order derives it from :data:`STAGES`: the
runner (:mod:`hafpipe.pipeline.runner`), the fingerprints (a stage's
fingerprint covers those of the files it :attr:`~Stage.reads`), the paths
of :class:`~hafpipe.pipeline.workspace.Workspace`, the stage commands and
``--until`` of the CLI, and the batch makefile
(:mod:`hafpipe.pipeline.makefile`).

A stage's code is named by its module (``hafpipe.stages.<name>``), imported
only when the stage runs, so this list is cheap to import (``--help``) and
the stage modules may import the pipeline package without a cycle.

Adding a stage: write ``hafpipe/stages/<name>.py`` with
``run(job) -> container`` (see :class:`~hafpipe.pipeline.runner.StageJob`),
a container class for its file in :mod:`hafpipe.io.runfiles` or
:mod:`hafpipe.io.results` (exported by :mod:`hafpipe.io`, named in
:attr:`Stage.containers`), and one :class:`Stage` entry here, in pipeline
order. Its command ``hafpipe <name>`` (help from :attr:`Stage.summary`;
an example line in ``hafpipe.cli.stages.EXAMPLES`` if you like), ``--until``,
the runner and the batch makefile follow from the entry.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

#: The file every run starts from: the images, cameras and matches file of
#: the run, written by ``hafpipe match`` / ``run`` (not a stage: it has no
#: configuration), and the command that produces it.
INPUTS = "inputs"
INPUTS_FILE = "inputs.json"
INPUTS_PRODUCER = "hafpipe match (or run)"

#: The parts of ``inputs.json`` a stage can read (:attr:`Stage.inputs`).
INPUT_PARTS = ("images", "cameras", "matches_file")


@dataclass(frozen=True)
class Stage:
    """One pipeline stage, as the runner sees it.

    Attributes
    ----------
    name : str
        Stage (and command) name; also the config section that enters its
        fingerprint.
    outputs : tuple of str
        Files it writes, relative to the run folder. The first holds the
        stored fingerprint; the others are written before it.
    reads : tuple of str
        Stages (or :data:`INPUTS`) whose files it reads: their stored
        fingerprints enter this stage's fingerprint (for :data:`INPUTS`,
        only the parts named in :attr:`inputs`).
    inputs : tuple of str
        The parts of ``inputs.json`` it reads, by content (:data:`INPUT_PARTS`:
        ``images`` — the two images' sha256, not their paths; ``cameras`` —
        the two 3×4 matrices, or without them the focal lengths of
        ``--focal-px``/``--focal-35mm`` and of the EXIF tags
        (:func:`hafpipe.pipeline.state.camera_part`); ``matches_file`` — its
        sha256): what enters its
        fingerprint, so that a new camera file does not redo the matching and
        moved images redo nothing.
    containers : tuple of str
        The :mod:`hafpipe.io` container class of each output (``"MatchSet"``).
    format_version : int
        Layout version of its files, the highest ``FORMAT_VERSION`` of its
        :attr:`containers` (enters the fingerprint).
    reads_if_present : tuple of str
        Stages read only when their file exists (render: the normals).
    only_if : str or None
        A condition the run must meet for :func:`~hafpipe.pipeline.runner.
        run_pipeline` to run the stage (``"calibrated"``: the normals need
        cameras); the stage's own command runs it regardless (and fails with
        its message).
    config_extra : tuple of str
        Further config sections in its fingerprint (fundamental: ``cameras``).
    fingerprinted : bool
        False for a stage that is cheap and always rewritten (the summary).
    progress : bool
        Whether it gets the command's progress reporter (long stages: match,
        segment, affine, estimate).
    updates_summary : bool
        A command running this stage alone also rewrites ``summary.json``
        (the stages whose results the summary's plane table shows).
    summary : str
        One line for ``--help``.
    """

    name: str
    outputs: tuple[str, ...]
    reads: tuple[str, ...]
    containers: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    reads_if_present: tuple[str, ...] = ()
    only_if: str | None = None
    config_extra: tuple[str, ...] = ()
    fingerprinted: bool = True
    progress: bool = False
    updates_summary: bool = False
    summary: str = ""

    @property
    def output(self) -> str:
        """The file that holds the stage's fingerprint (``outputs[0]``)."""
        return self.outputs[0]

    @property
    def sections(self) -> tuple[str, ...]:
        """The config sections it reads: its own and :attr:`config_extra`."""
        return (self.name, *self.config_extra)

    @property
    def format_version(self) -> int:
        """The highest ``FORMAT_VERSION`` of :attr:`containers` (imported on use)."""
        import hafpipe.io

        return max(getattr(hafpipe.io, c).FORMAT_VERSION for c in self.containers)

    @property
    def module(self):
        """The stage's code, ``hafpipe.stages.<name>`` (imported on first use)."""
        return importlib.import_module(f"hafpipe.stages.{self.name}")

    @property
    def command(self) -> str:
        """The command that writes its files, as error messages name it."""
        return f"hafpipe {self.name}"


STAGES: tuple[Stage, ...] = (
    Stage("match", ("matches.npz",), (INPUTS,), ("MatchSet",), inputs=("images", "matches_file"),
          progress=True,
          summary="ASIFT matching: matches.npz, each match with its local affine frame "
                  "(on demand: more simulated tilts when no homography verifies)."),
    Stage("fundamental", ("fundamental.npz",), (INPUTS, "match"), ("Fundamental",),
          inputs=("cameras",), config_extra=("cameras",),
          summary="Fundamental matrix: exact from the cameras, else USAC_MAGSAC; K, R, t "
                  "when calibrated (cameras, [cameras] K1, --focal-px/--focal-35mm or EXIF); "
                  "the scene model, planar (one plane explains the matches: F is not "
                  "determined) or general, with its evidence (fundamental.npz)."),
    Stage("segment", ("planes.npz",), ("match", "fundamental"), ("Planes",), progress=True,
          summary="Sequential-RANSAC plane segmentation with the HA 2-AC solver (planes.npz)."),
    Stage("affine", ("affines.npz",), (INPUTS, "match", "fundamental", "segment"), ("AffineSet",),
          inputs=("images",), progress=True,
          summary="Affine correspondences per plane: Delaunay/3PT, ASIFT, refined "
                  "(affines.npz)."),
    Stage("estimate", ("estimates.json",), (INPUTS, "match", "fundamental", "segment", "affine"),
          ("Estimates",), inputs=("images",), progress=True,
          updates_summary=True,
          summary="H of every plane by every method of estimate.methods (estimates.json). "
                  "hafpipe's own RANSAC scores with MAGSAC++ "
                  "(estimate.scoring = magsac | msac)."),
    Stage("normals", ("normals.json", "point_normals.npz"),
          ("match", "fundamental", "affine", "estimate"), ("Normals", "PointNormals"),
          only_if="calibrated",
          updates_summary=True,
          summary="Plane and per-point surface normals, calibrated runs only (normals.json)."),
    Stage("render", ("render/render.json",), (INPUTS, "match", "fundamental", "segment", "affine"),
          ("RenderFiles",), inputs=("images",),
          reads_if_present=("normals", "estimate"),
          summary="Overlay PNGs, PLY/GLB export and an off-screen 3D rendering (render/)."),
    Stage("summary", ("summary.json",), (INPUTS, "match"), ("Summary",),
          reads_if_present=("fundamental", "segment", "affine", "estimate", "normals"),
          fingerprinted=False,
          summary="Collect the run folder's results into DIR/summary.json."),
    Stage("report", ("report.html",), (INPUTS, "match"), ("ReportPage",),
          reads_if_present=("fundamental", "segment", "estimate", "normals", "render"),
          fingerprinted=False,
          summary="One self-contained page of the run, from summary.json and the render "
                  "stage's pictures (DIR/report.html): opens from disk, no network."),
)
"""Every stage, in the order they run; the summary and the report close every run."""

BY_NAME = {s.name: s for s in STAGES}

#: The unfingerprinted stages that close every run, in order: rewritten each
#: time (cheap), after the last stage asked for (``--until``).
FINAL = tuple(s.name for s in STAGES if not s.fingerprinted)

#: Stage names in order, the closing ones excluded (``hafpipe run --until``).
NAMES = tuple(s.name for s in STAGES if s.name not in FINAL)


def stage(name: str) -> Stage:
    """The :class:`Stage` called ``name`` (KeyError naming the known ones)."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown stage {name!r} (known: {', '.join(BY_NAME)})") from None


def output_file(name: str) -> str:
    """The file (relative to the run folder) that holds ``name``'s fingerprint;
    ``name`` is a stage or :data:`INPUTS`."""
    return INPUTS_FILE if name == INPUTS else stage(name).output


def producer(name: str) -> str:
    """The command that writes ``name``'s file (for "run … first" messages)."""
    return INPUTS_PRODUCER if name == INPUTS else stage(name).command


def redo_command(name: str, root) -> str:
    """The command line that (re)writes ``name``'s file in the run folder
    ``root``, for messages: ``hafpipe segment --out DIR``; the match (and the
    inputs) need the images again: ``hafpipe match IMAGE1 IMAGE2 … --out DIR``."""
    if name in (INPUTS, "match"):
        return ("hafpipe match IMAGE1 IMAGE2 [--cameras P1 P2 | --focal-px F] "
                f"[--matches FILE] --out {root}")
    return f"{stage(name).command} --out {root}"


def upto(last: str | None) -> tuple[Stage, ...]:
    """The stages from the first through ``last`` (every one for None), then
    the closing ones (:data:`FINAL`: the summary and the report)."""
    if last is None:
        return STAGES
    names = [s.name for s in STAGES]
    head = tuple(s for s in STAGES[: names.index(last) + 1] if s.name not in FINAL)
    return head + tuple(BY_NAME[n] for n in FINAL)
