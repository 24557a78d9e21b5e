"""Reading images: PNG, JPEG and Netpbm (PGM/PPM), grey or colour, 8 or 16 bit.

The pipeline works on 8-bit images; :func:`read_image` returns both the grey
image (for feature detection) and a BGR colour image (for drawing and
textures), whatever the file holds. Pixel coordinates follow OpenCV: the
centre of the top-left pixel is (0, 0), x to the right, y down.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .atomic import write_image_atomic
from .schema import require_file

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".pgm", ".ppm", ".pnm")
"""File extensions :func:`read_image` accepts (case-insensitive)."""

__all__ = ["IMAGE_EXTENSIONS", "read_image", "read_grey", "to_uint8", "write_image_atomic"]


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Convert a decoded image to uint8.

    16-bit values are rescaled by 255/65535 and rounded (65535 → 255), so a
    16-bit image saved from an 8-bit one (``v · 257``) comes back exactly.
    """
    if image.dtype == np.uint8:
        return image
    if image.dtype == np.uint16:
        return ((image.astype(np.uint32) * 255 + 32767) // 65535).astype(np.uint8)
    raise InputError(f"unsupported pixel type {image.dtype} (expected 8 or 16 bit)")


def read_grey(path) -> np.ndarray:
    """Read an image file as a grey 8-bit array only (the grey of :func:`read_image`).

    The same values as ``read_image(path)[0]``; the colour image is not kept
    (for the stages that need only grey: a 24 MP photo's colour is 72 MB).

    Raises
    ------
    InputError
        As :func:`read_image`.
    """
    return _decode(path, want_colour=False)[0]


def read_image(path) -> tuple[np.ndarray, np.ndarray]:
    """Read an image file as grey and colour 8-bit arrays.

    Parameters
    ----------
    path : str or Path
        A ``.png``, ``.jpg``/``.jpeg``, ``.pgm``, ``.ppm`` or ``.pnm`` file;
        grey, colour or with alpha (dropped); 8 or 16 bits per channel
        (16-bit is rescaled to 8-bit). Pixels are returned as stored: a
        JPEG's EXIF orientation tag is ignored, as by the tools that made the
        correspondences of the public data sets.

    Returns
    -------
    grey : (H, W) uint8
        Luminance (OpenCV's BGR→grey weights), or the file's own grey values.
    colour : (H, W, 3) uint8
        BGR (OpenCV's channel order); three copies of ``grey`` for a grey file.

    Raises
    ------
    InputError
        The file does not exist, is a folder, is empty, has an unsupported
        extension, or cannot be decoded (corrupt or truncated).
    """
    return _decode(path, want_colour=True)


def _decode(path, want_colour: bool):
    import cv2

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in IMAGE_EXTENSIONS:
        raise InputError(f"cannot read image {path}: unsupported extension {path.suffix!r} "
                         f"(expected one of {', '.join(IMAGE_EXTENSIONS)})")
    require_file(path, "image")
    try:
        raw = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise InputError(f"cannot read image {path}: {exc.strerror or exc}") from None
    # imdecode instead of imread: no silent None on a path with non-ASCII
    # characters, and the bytes are read once.
    image = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED)
    del raw
    if image is None or image.size == 0:
        raise InputError(f"cannot decode image {path}: corrupt, truncated or not a "
                         f"{ext[1:].upper()} file")
    image = to_uint8(image)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        grey = np.ascontiguousarray(image)
        colour = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR) if want_colour else None
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        colour = np.ascontiguousarray(image[:, :, :3])
        del image
        grey = cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY)
        if not want_colour:
            colour = None
    else:  # pragma: no cover - OpenCV decodes to 1, 3 or 4 channels
        raise InputError(f"cannot read image {path}: unexpected shape {image.shape}")
    return grey, colour
