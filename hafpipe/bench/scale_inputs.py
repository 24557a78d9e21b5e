"""Inputs of the scale benchmark: the bundled sample resampled to a given size.

The sample pair (``data_samples/corner_*``, 640×480, calibrated) is resized
with ``cv2.resize`` (bicubic up, area down) to a number of megapixels; the
cameras follow the pixels. With OpenCV's pixel-centre convention (centre of
the top-left pixel at (0, 0)) a resize by the realised factors
``sx = W'/W``, ``sy = H'/H`` maps ``x ↦ (x + ½)·s − ½``, i.e. the 3×3 matrix
:func:`resample_matrix` ``T``, so the resized camera is ``P' = T P`` and the
homography of a plane ``H' = T₂ H T₁⁻¹``.
"""
from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .common import PROJECT_ROOT

SAMPLE_DIR = PROJECT_ROOT / "data_samples"
"""The bundled calibrated sample (``corner_1.png``, ``corner_1.P``, …, ``truth.json``)."""


def resample_matrix(sx: float, sy: float) -> np.ndarray:
    """The 3×3 map of pixel coordinates under a resize by (sx, sy): ``x' = (x + ½)s − ½``."""
    return np.array([[sx, 0.0, 0.5 * (sx - 1.0)],
                     [0.0, sy, 0.5 * (sy - 1.0)],
                     [0.0, 0.0, 1.0]])


def size_for_megapixels(shape: tuple[int, int], megapixels: float) -> tuple[int, int]:
    """(width, height) of about ``megapixels`` MP with the aspect of ``shape`` = (h, w)."""
    h, w = shape[:2]
    if not (megapixels > 0 and math.isfinite(megapixels)):
        raise InputError(f"megapixels must be a positive number, got {megapixels!r}")
    s = math.sqrt(megapixels * 1e6 / (w * h))
    return max(16, round(w * s)), max(16, round(h * s))


@dataclass(frozen=True)
class ScaledPair:
    """Files of one resized sample pair, and the factors that made it."""

    image1: Path
    image2: Path
    camera1: Path
    camera2: Path
    size: tuple[int, int]          # (width, height) of both images
    T: np.ndarray                  # resample_matrix of the resize (both images)

    @property
    def megapixels(self) -> float:
        """Pixels per image, in millions."""
        return self.size[0] * self.size[1] / 1e6


def write_scaled_sample(out_dir, megapixels: float, sample_dir=SAMPLE_DIR) -> ScaledPair:
    """Write the sample pair resized to about ``megapixels`` into ``out_dir``.

    Files: ``corner_1.png``, ``corner_2.png`` (PNG, fast compression) and the
    cameras ``corner_1.P``, ``corner_2.P`` (``P' = T P``). An existing file of
    the same size is kept (the resize is deterministic).

    Returns
    -------
    ScaledPair
    """
    import cv2

    from ..io.cameras import read_camera, write_camera
    from ..io.images import read_image, write_image_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sample_dir = Path(sample_dir)
    paths = {}
    T = None
    size = None
    for k in (1, 2):
        _, colour = read_image(sample_dir / f"corner_{k}.png")
        h, w = colour.shape[:2]
        size = size_for_megapixels((h, w), megapixels)
        if abs(size[0] / w - 1.0) < 0.02:
            size = (w, h)
        T = resample_matrix(size[0] / w, size[1] / h)
        img_path = out / f"corner_{k}.png"
        if size == (w, h):
            if not img_path.is_file() or img_path.read_bytes() != (
                    sample_dir / f"corner_{k}.png").read_bytes():
                shutil.copyfile(sample_dir / f"corner_{k}.png", img_path)
        elif not img_path.is_file() or _png_size(img_path) != size:
            interp = cv2.INTER_CUBIC if size[0] > w else cv2.INTER_AREA
            big = cv2.resize(colour, size, interpolation=interp)
            write_image_atomic(img_path, big, png_compression=1)
            del big
        cam_path = out / f"corner_{k}.P"
        if size == (w, h):
            shutil.copyfile(sample_dir / f"corner_{k}.P", cam_path)
        else:
            write_camera(cam_path, T @ read_camera(sample_dir / f"corner_{k}.P"))
        paths[k] = (img_path, cam_path)
    return ScaledPair(paths[1][0], paths[2][0], paths[1][1], paths[2][1], size, T)


def _png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG header, None if it is not one."""
    head = path.read_bytes()[:24]
    if head[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
