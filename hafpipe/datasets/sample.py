"""The bundled rendered sample (``data_samples/``): a calibrated synthetic
pair with exact ground truth.

The folder holds the two images, their projection matrices, per-view plane
label images and ``truth.json`` (the format is read and written by
:mod:`hafpipe.io.truth`; the scene is made by
:mod:`hafpipe.synthetic.rendered`). :func:`read_sample` returns the pair
with its truth; :meth:`SamplePair.plane_of` tells which true plane a point
of image 1 sees.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["SamplePair", "read_sample", "DEFAULT_FOLDER"]

#: The bundled sample, beside the package.
DEFAULT_FOLDER = Path(__file__).resolve().parents[2] / "data_samples"


@dataclass(frozen=True, eq=False)
class SamplePair:
    """A rendered pair and its ground truth.

    Attributes
    ----------
    name : the scene's name (``truth.json``'s ``name``, else the folder's).
    image1, image2 : image paths; camera1, camera2 : ``.P`` paths.
    truth : :class:`hafpipe.io.truth.SceneTruth` (K, R, t, F, the planes
        with their H).
    """

    name: str
    image1: Path
    image2: Path
    camera1: Path
    camera2: Path
    truth: object

    def labels(self, view: int = 1) -> np.ndarray:
        """(H, W) label image of a view: a plane's ``id``, or the background label."""
        from ..io.images import read_image

        return read_image(self.truth.path(f"labels_{view}"))[0]

    def plane_of(self, x1) -> np.ndarray:
        """(N,) index into ``truth.planes`` of the plane each point (N, 2) of
        image 1 sees (nearest pixel), −1 for the background."""
        labels = self.labels(1)
        lut = np.full(256, -1, np.int64)
        for k, p in enumerate(self.truth.planes):
            lut[p.id] = k
        h, w = labels.shape
        x1 = np.asarray(x1, np.float64)
        c = np.clip(np.rint(x1[:, 0]).astype(np.int64), 0, w - 1)
        r = np.clip(np.rint(x1[:, 1]).astype(np.int64), 0, h - 1)
        return lut[labels[r, c]]


def read_sample(folder=None) -> SamplePair:
    """The rendered pair of a ``data_samples``-layout folder with its truth.

    Parameters
    ----------
    folder : the folder holding ``truth.json`` (default :data:`DEFAULT_FOLDER`).

    Raises
    ------
    InputError
        No folder or no readable ``truth.json``, or a file it names missing.
    """
    from ..io.truth import load_truth

    root = Path(DEFAULT_FOLDER if folder is None else folder)
    if not root.is_dir():
        raise InputError(f"sample folder not found: {root}")
    truth = load_truth(root / "truth.json")
    paths = {role: truth.path(role) for role in ("image_1", "image_2", "camera_1", "camera_2")}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise InputError(f"{root}: truth.json names missing files: {', '.join(missing)}")
    return SamplePair(name=str(truth.extra.get("name", root.name)), image1=paths["image_1"],
                      image2=paths["image_2"], camera1=paths["camera_1"],
                      camera2=paths["camera_2"], truth=truth)
