"""The focal length of a photo from its EXIF tags, in pixels of the stored image.

:func:`read_exif_focal` reads the tags with Pillow and returns an
:class:`ExifFocal`: the focal length in pixels of the image *as hafpipe
decodes it* (:func:`hafpipe.io.images.read_image` keeps the stored pixels and
ignores the ``Orientation`` tag, so the focal length, the principal point
and every match refer to the stored, unrotated pixel grid), where it came
from, and a warning per tag that was present but unusable. It never raises
for a bad tag: a garbage value is ignored with a warning (and the next
source tried); a file Pillow cannot parse gives no focal length.

Sources, in order (the first usable one wins):

1. ``FocalLengthIn35mmFilm`` (mm): ``f_px = f35 / 36 × long side``. The
   35 mm equivalent is taken as referring to the **36 mm width** of the
   36×24 mm frame (the width-based definition). Makers that derive it from
   the diagonal (43.27 mm) give the same number for a 3:2 image (the
   frame's own shape); for a 4:3 image a diagonal-based figure makes this
   formula's focal length 3.8 % short, for 16:9 4.8 % long. The
   width-based convention is used because it is exact for the 3:2 sensors
   of system cameras, needs no aspect-ratio assumption, and is the one most
   photogrammetry tools use; the focal-length check of
   :func:`hafpipe.diagnostics.focal_check` reports a photo whose
   focal length the matches contradict.
2. ``FocalLength`` (mm) with the sensor width of the camera model
   (``Make``/``Model``) in :data:`SENSOR_WIDTH_MM`:
   ``f_px = f_mm / sensor width × long side`` (the sensor's long side
   images the photo's long side; a crop to another aspect ratio that keeps
   the width keeps this exact).
3. ``FocalLength`` (mm) with ``FocalPlaneXResolution`` /
   ``FocalPlaneResolutionUnit`` (pixels per inch, cm or mm of the sensor at
   the camera's full resolution; unit 2 = inch, the EXIF default, 3 = cm,
   4 = mm, 5 = µm): ``f_px = f_mm × pixels per mm``, scaled by
   ``long side / max(PixelXDimension, PixelYDimension)`` when those tags
   say the photo was stored at another size than the sensor's.

Rounding: ``FocalLengthIn35mmFilm`` is an integer number of millimetres, so
it fixes the focal length to ±0.5 mm (±1.4 % at 36 mm).
"""
from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

__all__ = ["SENSOR_WIDTH_MM", "ExifFocal", "read_exif_focal", "focal_from_35mm",
           "FOCAL_MIN_FRACTION", "FOCAL_MAX_FRACTION"]

#: Sensor width (mm, the long side) of some camera models, by normalised
#: ``Model`` (lower case, single spaces, the ``Make`` prefix removed): the
#: makers' published sensor sizes. Cameras that write
#: ``FocalLengthIn35mmFilm`` (almost every phone and most recent cameras)
#: need no entry.
SENSOR_WIDTH_MM: dict[str, float] = {
    "eos 5d mark iv": 36.0,        # Canon, full frame 36 × 24
    "eos 5d mark iii": 36.0,
    "eos 80d": 22.3,               # Canon APS-C 22.3 × 14.9
    "eos 700d": 22.3,
    "d850": 35.9,                  # Nikon, 35.9 × 23.9
    "d7500": 23.5,                 # Nikon DX 23.5 × 15.7
    "ilce-7m3": 35.6,              # Sony α7 III, 35.6 × 23.8
    "ilce-6000": 23.5,             # Sony α6000, 23.5 × 15.6
    "x-t3": 23.5,                  # Fujifilm, 23.5 × 15.6
    "dc-gh5": 17.3,                # Panasonic, Four Thirds 17.3 × 13.0
    "e-m10": 17.3,                 # Olympus OM-D E-M10, 17.3 × 13.0
    "dsc-rx100": 13.2,             # Sony, 1-inch 13.2 × 8.8
    "powershot g7 x": 13.2,        # Canon, 1-inch 13.2 × 8.8
}

#: Plausible focal lengths, as a fraction of the image's long side: outside
#: [:data:`FOCAL_MIN_FRACTION`, :data:`FOCAL_MAX_FRACTION`] (a field of view
#: wider than 170° or narrower than 1°) a tag is taken for garbage.
FOCAL_MIN_FRACTION = 0.044
FOCAL_MAX_FRACTION = 57.0

#: EXIF tag numbers (Pillow's ``ExifTags.Base``).
_MAKE, _MODEL, _ORIENTATION = 0x010F, 0x0110, 0x0112
_FOCAL_LENGTH, _FOCAL_35MM = 0x920A, 0xA405
_PLANE_XRES, _PLANE_UNIT = 0xA20E, 0xA210
_PIXEL_X, _PIXEL_Y = 0xA002, 0xA003
_EXIF_IFD = 0x8769
#: mm per FocalPlaneResolutionUnit.
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}


@dataclass(frozen=True)
class ExifFocal:
    """What the EXIF tags of one image say about its camera.

    Attributes
    ----------
    focal_px : float or None
        Focal length in pixels of the stored image (None: no usable tag).
    focal_from : str or None
        ``"FocalLengthIn35mmFilm"``, ``"FocalLength + sensor table"`` or
        ``"FocalLength + FocalPlaneXResolution"``.
    make, model : str or None
    orientation : int or None
        The ``Orientation`` tag (1–8), recorded only: hafpipe uses the
        stored pixels.
    focal_35mm, focal_mm : float or None
        The tags as read (usable or not, when numeric).
    warnings : list of str
        One per tag that was present but unusable.
    """

    focal_px: float | None = None
    focal_from: str | None = None
    make: str | None = None
    model: str | None = None
    orientation: int | None = None
    focal_35mm: float | None = None
    focal_mm: float | None = None
    warnings: list = field(default_factory=list)

    def as_dict(self) -> dict:
        """The record ``inputs.json`` keeps (``exif`` of each image)."""
        return asdict(self)


def focal_from_35mm(f35: float, width: int, height: int) -> float:
    """Focal length in pixels from a 35 mm equivalent: ``f35 / 36 × long side``.

    Parameters
    ----------
    f35 : float
        35 mm equivalent focal length (mm), width-based (see the module docstring).
    width, height : int
        The stored image's size (px).

    Returns
    -------
    float
    """
    return float(f35) / 36.0 * max(int(width), int(height))


def _number(value) -> float | None:
    """A finite float from an EXIF value (int, IFDRational, 1-tuple), else None."""
    if isinstance(value, tuple) and len(value) == 1:
        value = value[0]
    if isinstance(value, (bytes, str)) or value is None:
        return None
    try:
        x = float(value)
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        return None
    return x if math.isfinite(x) else None


def _text(value) -> str | None:
    if isinstance(value, bytes):
        value = value.decode("latin-1", "replace")
    if not isinstance(value, str):
        return None
    value = value.replace("\x00", "").strip()
    return value or None


def normalised_model(make: str | None, model: str | None) -> str | None:
    """``Model`` as :data:`SENSOR_WIDTH_MM` keys it: lower case, single
    spaces, without a leading ``Make`` (``"Canon EOS 80D"`` → ``"eos 80d"``)."""
    if not model:
        return None
    m = re.sub(r"\s+", " ", model).strip().lower()
    for word in filter(None, [(make or "").strip().lower(), (make or "").split(" ")[0].lower()]):
        if m.startswith(word + " "):
            m = m[len(word) + 1:]
            break
    return m


def read_exif_focal(path, width: int, height: int) -> ExifFocal | None:
    """The focal length (px) of a stored image from its EXIF tags.

    Parameters
    ----------
    path : path-like
        The image file (any format Pillow opens; PNG, PGM without EXIF give None).
    width, height : int
        The image's stored size in pixels, as hafpipe decodes it.

    Returns
    -------
    ExifFocal or None
        None when the file has no EXIF block (or Pillow cannot read it); an
        :class:`ExifFocal` otherwise, ``focal_px`` None when no tag is usable.
        Never raises for the file's content.
    """
    try:
        from PIL import Image

        with Image.open(Path(path)) as im:
            exif = im.getexif()
            base = dict(exif)
            sub = dict(exif.get_ifd(_EXIF_IFD)) if base else {}
    except Exception as exc:   # noqa: BLE001 - a photo's metadata must never stop a run
        return ExifFocal(warnings=[f"{Path(path).name}: EXIF unreadable ({type(exc).__name__}): "
                                   "ignored"])
    if not base and not sub:
        return None
    tags = {**base, **sub}
    name = Path(path).name
    long_side = max(int(width), int(height))
    lo, hi = FOCAL_MIN_FRACTION * long_side, FOCAL_MAX_FRACTION * long_side
    warnings: list[str] = []
    make, model = _text(tags.get(_MAKE)), _text(tags.get(_MODEL))
    orientation = _number(tags.get(_ORIENTATION))
    orientation = int(orientation) if orientation in (1, 2, 3, 4, 5, 6, 7, 8) else None
    f35 = _number(tags.get(_FOCAL_35MM))
    fmm = _number(tags.get(_FOCAL_LENGTH))

    def plausible(f_px, tag, raw):
        if f_px is not None and lo <= f_px <= hi and f_px > 0:
            return True
        warnings.append(f"{name}: EXIF {tag} = {raw!r} is not a usable focal length "
                        f"({'→ %.4g px ' % f_px if f_px is not None else ''}for a "
                        f"{width}×{height} image): ignored")
        return False

    result = None
    if _FOCAL_35MM in tags and tags.get(_FOCAL_35MM) not in (0, None):
        # 0 means "unknown" in EXIF: no warning for it
        f_px = focal_from_35mm(f35, width, height) if f35 is not None else None
        if plausible(f_px, "FocalLengthIn35mmFilm", tags.get(_FOCAL_35MM)):
            result = (f_px, "FocalLengthIn35mmFilm")
    fmm_ok = None
    if result is None and _FOCAL_LENGTH in tags:
        if fmm is not None and fmm > 0:
            fmm_ok = fmm
        elif tags.get(_FOCAL_LENGTH) not in (0,):
            warnings.append(f"{name}: EXIF FocalLength = {tags.get(_FOCAL_LENGTH)!r} is not a "
                            "usable focal length: ignored")
    if result is None and fmm_ok is not None:
        key = normalised_model(make, model)
        if key in SENSOR_WIDTH_MM:
            f_px = fmm_ok / SENSOR_WIDTH_MM[key] * long_side
            if plausible(f_px, "FocalLength", tags.get(_FOCAL_LENGTH)):
                result = (f_px, "FocalLength + sensor table")
    if result is None and fmm_ok is not None and _PLANE_XRES in tags:
        res = _number(tags.get(_PLANE_XRES))
        unit = _number(tags.get(_PLANE_UNIT, 2))
        if res is None or res <= 0 or unit not in _UNIT_MM:
            warnings.append(f"{name}: EXIF FocalPlaneXResolution = {tags.get(_PLANE_XRES)!r} "
                            f"(unit {tags.get(_PLANE_UNIT, 2)!r}) is not usable: ignored")
        else:
            per_mm = res / _UNIT_MM[int(unit)]
            px, py = _number(tags.get(_PIXEL_X)), _number(tags.get(_PIXEL_Y))
            full = max(px or 0.0, py or 0.0)
            scale = long_side / full if full > 0 else 1.0
            f_px = fmm_ok * per_mm * scale
            if plausible(f_px, "FocalLength", tags.get(_FOCAL_LENGTH)):
                result = (f_px, "FocalLength + FocalPlaneXResolution")
    return ExifFocal(focal_px=None if result is None else float(result[0]),
                     focal_from=None if result is None else result[1], make=make, model=model,
                     orientation=orientation, focal_35mm=f35, focal_mm=fmm, warnings=warnings)
