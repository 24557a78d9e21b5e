"""Every file format hafpipe reads or writes, in one place.

* :mod:`~hafpipe.io.atomic` — atomic writes (temp file + fsync + rename) of
  bytes, text, JSON, ``.npz`` and images;
* :mod:`~hafpipe.io.schema` — versioned ``.npz``/``.json`` containers with
  ``kind`` and ``format_version`` fields (:func:`save_npz`, :func:`load_npz`,
  :func:`save_json`, :func:`load_json`);
* :mod:`~hafpipe.io.images` — :func:`read_image` (PNG/JPEG/PGM/PPM, grey or
  colour, 8/16 bit → 8-bit grey + BGR);
* :mod:`~hafpipe.io.cameras` — Oxford ``.P`` projection matrices;
* :mod:`~hafpipe.io.matrices` — small text matrices (homographies);
* :mod:`~hafpipe.io.matches` — external correspondences (plain text,
  ``_pts.txt``, AdelaideRMF ``.mat``);
* :mod:`~hafpipe.io.truth` — ground truth of synthetic scenes (``truth.json``);
* :mod:`~hafpipe.io.containers` — the containers' common base (mapping
  access to their fields, the save/validation helpers);
* :mod:`~hafpipe.io.runfiles` — the run folder's input and array files as
  typed containers (:class:`RunInputs`, :class:`MatchSet`,
  :class:`Fundamental`, :class:`Planes`, :class:`AffineSet`), each with
  ``save``/``load``;
* :mod:`~hafpipe.io.results` — the result files' containers
  (:class:`Estimates`, :class:`Normals`, :class:`PointNormals`,
  :class:`RenderFiles`, :class:`Summary`, :class:`ReportPage`);
* :mod:`~hafpipe.io.pairlist` — pair-list files of ``hafpipe batch``
  (``IMAGE1 IMAGE2 [P1 P2] [name=NAME]`` per line, every line checked);
* :mod:`~hafpipe.io.batchrecord` — ``batch.json``, the batch's record.

Every problem a user can cause raises :class:`hafpipe.errors.InputError`
with a one-line message naming the file (and line, for text files).
"""
from .atomic import (atomic_write, write_bytes_atomic, write_image_atomic, write_json_atomic,
                     write_npz_atomic, write_text_atomic)
from .cameras import (camera_centre, check_camera, decompose_projection, projection_matrix,
                      read_camera, write_camera)
from .images import IMAGE_EXTENSIONS, read_image
from .matches import (MATCH_FORMATS, Matches, guess_match_format, read_adelaide_images,
                      read_adelaide_mat, read_matches, read_matches_txt, read_pts_txt,
                      write_matches_txt)
from .matrices import read_homography, read_matrix, write_matrix
from .schema import Document, load_json, load_npz, read_json, save_json, save_npz
from .results import Estimates, Normals, PointNormals, RenderFiles, ReportPage, Summary
from .runfiles import AffineSet, Fundamental, MatchSet, Planes, RunInputs
from .truth import PlaneTruth, SceneTruth, load_truth, save_truth

__all__ = [
    "atomic_write", "write_bytes_atomic", "write_text_atomic", "write_json_atomic",
    "write_npz_atomic", "write_image_atomic",
    "Document", "save_npz", "load_npz", "save_json", "load_json", "read_json",
    "IMAGE_EXTENSIONS", "read_image",
    "read_camera", "write_camera", "check_camera", "projection_matrix", "camera_centre",
    "decompose_projection",
    "read_matrix", "write_matrix", "read_homography",
    "Matches", "MATCH_FORMATS", "guess_match_format", "read_matches", "read_matches_txt",
    "read_pts_txt", "read_adelaide_mat", "read_adelaide_images", "write_matches_txt",
    "SceneTruth", "PlaneTruth", "load_truth", "save_truth",
    "RunInputs", "MatchSet", "Fundamental", "Planes", "AffineSet", "Estimates", "Normals",
    "PointNormals", "RenderFiles", "Summary", "ReportPage",
]
