"""Procedural textures of the rectangles and their anisotropic mip-mapped sampling.

Textures are multi-scale and non-periodic (value noise of several octaves +
random ellipses, rectangles, triangles and strokes with a power-law size
distribution, from a fixed seed). Sampling is trilinear in a Gaussian mip
pyramid, with several samples along the major axis of a pixel's footprint
(anisotropic filtering), so a grazing ground plane neither aliases nor blurs.
"""
from __future__ import annotations

import numpy as np

from .corner import Patch, Scene

__all__ = ["procedural_texture", "texture_shape", "patch_textures"]

_REMAP_WIDTH = 16384  # cv2.remap needs dst.cols < SHRT_MAX


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cell: float) -> np.ndarray:
    """Band-limited noise of unit std at scale ``cell`` px (bicubic-upsampled white noise)."""
    import cv2

    h, w = shape
    gh, gw = int(np.ceil(h / cell)) + 4, int(np.ceil(w / cell)) + 4
    coarse = rng.standard_normal((gh, gw)).astype(np.float32)
    if cell <= 1:
        return coarse[:h, :w]
    up = cv2.resize(coarse, (int(round(gw * cell)), int(round(gh * cell))),
                    interpolation=cv2.INTER_CUBIC)
    off = int(round(2 * cell))
    out = up[off:off + h, off:off + w]
    return out / max(float(out.std()), 1e-6)


def _ellipse(rng, radii, aspect):
    phi = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    return np.stack([np.cos(phi), np.sin(phi)], -1)[None] * \
        np.stack([radii, radii * aspect], -1)[:, None]


def _rectangle(rng, radii, aspect):
    return np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)[None] * \
        np.stack([radii, radii * aspect], -1)[:, None]


def _triangle(rng, radii, aspect):
    phi = rng.uniform(0, 2 * np.pi, (radii.size, 3)) + np.array([0, 2.1, 4.2])
    return np.stack([np.cos(phi), np.sin(phi)], -1) * radii[:, None, None]


def _stroke(rng, radii, aspect):
    """A long thin rectangle (a line of some width)."""
    width = np.maximum(radii * aspect * 0.15, 0.6)
    return np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)[None] * \
        np.stack([radii * 1.5, width], -1)[:, None]


_SHAPES = (_ellipse, _rectangle, _triangle, _stroke)
"""Shape kinds of the dead-leaves layer: ``f(rng, radii, aspect)`` → (n, k, 2)
vertices centred on the origin, before rotation."""


def _polygons(rng, shape, centres, radii, aspect, angles):
    """Vertices (n, k, 2) of n random shapes of one kind, rotated and placed."""
    local = shape(rng, radii, aspect)
    c, s = np.cos(angles), np.sin(angles)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
    return centres[:, None, :] + local @ np.swapaxes(rot, -1, -2)


def procedural_texture(shape: tuple[int, int], palette, seed: int,
                       min_radius: float = 2.5, coverage: float = 0.6) -> np.ndarray:
    """A multi-scale, non-periodic BGR texture (H, W, 3) uint8.

    Layers, from coarse to fine: a base colour blended with the accent
    colours by low-frequency value noise; "dead leaves" of random ellipses,
    rectangles, triangles and strokes whose radii follow a power law (equal
    coverage per octave, from a sixth of the texture down to
    ``min_radius`` px), drawn with anti-aliasing, large first; and a
    luminance modulation by value noise of five octaves (1.5 to 300 px).

    Parameters
    ----------
    shape : (H, W)
    palette : sequence of BGR triples (base colour first)
    seed : int
    min_radius : float
        Smallest shape radius in texture pixels.
    coverage : float
        Expected share of the area covered by the shapes of each octave.
    """
    import cv2

    rng = np.random.default_rng(seed)
    h, w = shape
    pal = np.asarray(palette, dtype=np.float32)
    # 1. Colour field: base blended towards accent colours by smooth noise,
    #    computed at 1/8 resolution (it has no detail finer than ~100 px).
    small = (max(2, -(-h // 8)), max(2, -(-w // 8)))
    colour = np.broadcast_to(pal[0], small + (3,)).astype(np.float32)
    for acc in pal[1:3]:
        m = np.clip(0.5 + 0.35 * _value_noise(rng, small, 180.0 / 8), 0.0, 1.0)[..., None]
        m = m * m * 0.8
        colour = colour * (1 - m) + acc * m
    img = cv2.resize(np.clip(np.round(colour), 0, 255).astype(np.uint8), (w, h),
                     interpolation=cv2.INTER_LINEAR)
    # 2. Dead leaves, octave by octave, large to small.
    shift = 4  # subpixel vertex precision for fillPoly (1/16 px)
    r_max = min(h, w) / 6.0
    n_oct = max(1, int(np.floor(np.log2(r_max / min_radius))))
    for o in range(n_oct):
        r_hi = r_max / 2 ** o
        r_lo = r_hi / 2
        # shapes of radius ~r cover ~π r² each: coverage of area per octave
        n = int(coverage * h * w / (np.pi * (0.75 * r_hi) ** 2))
        if n == 0:
            continue
        radii = r_lo * 2 ** rng.uniform(0, 1, n)
        centres = rng.uniform([0, 0], [w, h], (n, 2))
        aspect = rng.uniform(0.3, 1.0, n)
        angles = rng.uniform(0, np.pi, n)
        kind_of = rng.integers(0, len(_SHAPES), n)
        colour_idx = rng.integers(0, len(pal), n)
        lightness = rng.uniform(0.55, 1.35, n)
        colours = np.clip(pal[colour_idx] * lightness[:, None], 0, 255)
        # Big shapes one by one (exact overlap order); small ones batched by
        # quantized colour (fillPoly XORs overlaps within a batch: more texture).
        batched = n > 400
        for kind_id, shape_fn in enumerate(_SHAPES):
            sel = np.flatnonzero(kind_of == kind_id)
            if sel.size == 0:
                continue
            verts = _polygons(rng, shape_fn, centres[sel], radii[sel], aspect[sel],
                              angles[sel])
            verts = np.round(verts * (1 << shift)).astype(np.int32)
            if not batched:
                for i, j in enumerate(sel):
                    cv2.fillPoly(img, [verts[i]], tuple(float(c) for c in colours[j]),
                                 cv2.LINE_AA, shift)
                continue
            q = np.round(colours[sel] / 16.0).astype(np.int64)
            key = (q[:, 0] * 64 + q[:, 1]) * 64 + q[:, 2]
            for kval in np.unique(key):
                grp = np.flatnonzero(key == kval)
                col = tuple(float(c) for c in (q[grp[0]] * 16.0).clip(0, 255))
                cv2.fillPoly(img, list(verts[grp]), col, cv2.LINE_AA, shift)
    # 3. Luminance grain of several octaves.
    lum = np.ones((h, w), np.float32)
    for cell, amp in ((300.0, 0.10), (60.0, 0.08), (15.0, 0.07), (5.0, 0.06), (1.5, 0.05)):
        lum += amp * _value_noise(rng, shape, cell)
    for r0 in range(0, h, 512):  # in blocks: a float copy of the whole texture is large
        block = img[r0:r0 + 512].astype(np.float32) * lum[r0:r0 + 512, :, None]
        img[r0:r0 + 512] = np.clip(np.round(block), 0, 255).astype(np.uint8)
    return img


def texture_shape(patch: Patch, pixels_per_metre: float) -> tuple[int, int]:
    """Size of a patch's texture image.

    Parameters
    ----------
    patch : Patch
    pixels_per_metre : float

    Returns
    -------
    (rows, cols)
        Rows along ``axis_v``, columns along ``axis_u``, one more than the
        patch size in texture pixels (the texels sit on the edges).
    """
    Lu, Lv = patch.size
    return int(np.ceil(Lv * pixels_per_metre)) + 1, int(np.ceil(Lu * pixels_per_metre)) + 1


def patch_textures(scene: Scene) -> list[list[np.ndarray]]:
    """Mip pyramids (level 0 first) of every patch's procedural texture."""
    import cv2

    pyramids = []
    for p in scene.patches:
        level = procedural_texture(texture_shape(p, scene.pixels_per_metre), p.palette, p.seed)
        levels = [level]
        while min(level.shape[:2]) > 16:
            level = cv2.pyrDown(level)  # level k pixel i is centred on level-0 pixel 2ᵏ i
            levels.append(level)
        pyramids.append(levels)
    return pyramids


def _remap(src: np.ndarray, mx: np.ndarray, my: np.ndarray) -> np.ndarray:
    """Bilinear lookup of (M,) float coordinates in ``src``; returns (M, C) float32."""
    import cv2

    M = mx.size
    rows = int(np.ceil(M / _REMAP_WIDTH))
    pad = rows * _REMAP_WIDTH - M
    fx = np.pad(mx.astype(np.float32), (0, pad)).reshape(rows, _REMAP_WIDTH)
    fy = np.pad(my.astype(np.float32), (0, pad)).reshape(rows, _REMAP_WIDTH)
    out = cv2.remap(src, fx, fy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(rows * _REMAP_WIDTH, -1)[:M].astype(np.float32)


def _sample_mipmapped(levels: list[np.ndarray], tx: np.ndarray, ty: np.ndarray,
                      lod: np.ndarray) -> np.ndarray:
    """Trilinear texture lookup at level-0 coordinates with fractional levels ``lod``."""
    lod = np.clip(lod, 0.0, len(levels) - 1.0)
    lo = np.floor(lod).astype(np.int64)
    frac = (lod - lo).astype(np.float32)[:, None]
    out = np.zeros((tx.size, 3), np.float32)
    for k in np.unique(lo):
        sel = np.flatnonzero(lo == k)
        s = 0.5 ** k
        a = _remap(levels[k], tx[sel] * s, ty[sel] * s)
        if k + 1 < len(levels):
            b = _remap(levels[k + 1], tx[sel] * s * 0.5, ty[sel] * s * 0.5)
            a = a * (1 - frac[sel]) + b * frac[sel]
        out[sel] = a
    return out


def _footprint_axes(J: np.ndarray):
    """Singular values σ1 ≥ σ2 (M,) of 2×2 Jacobians (M, 2, 2) and the major axis σ1·u1.

    Closed form from the eigen-decomposition of the symmetric ``J Jᵀ``
    (``[[p, q], [q, r]]``): λ = (p + r)/2 ± √(((p − r)/2)² + q²), major
    direction at angle ½·atan2(2q, p − r).
    """
    JJ = J @ np.swapaxes(J, -1, -2)
    p, q, r = JJ[:, 0, 0], JJ[:, 0, 1], JJ[:, 1, 1]
    mean, rad = 0.5 * (p + r), np.hypot(0.5 * (p - r), q)
    s1 = np.sqrt(np.maximum(mean + rad, 1e-18))
    s2 = np.sqrt(np.maximum(mean - rad, 1e-18))
    phi = 0.5 * np.arctan2(2 * q, p - r)
    major = np.stack([np.cos(phi), np.sin(phi)], axis=1) * s1[:, None]
    return s1, s2, major


def _sample_anisotropic(levels: list[np.ndarray], tx: np.ndarray, ty: np.ndarray,
                        J: np.ndarray, max_samples: int = 8) -> np.ndarray:
    """Anisotropic filtered lookup of a pixel footprint in a mip pyramid.

    The footprint of a pixel in the texture is the ellipse of the Jacobian
    ``J`` (texture px per image px), with axes σ1 ≥ σ2. It is covered by
    ``N = min(⌈σ1/σ2⌉, max_samples)`` trilinear samples spread along the
    major axis, each at the level of a footprint of size σ1/N (the same
    scheme as GPU anisotropic filtering): a grazing ground plane stays sharp
    across and does not alias along.
    """
    s1, s2, major = _footprint_axes(J)
    n = np.clip(np.ceil(s1 / s2), 1, max_samples).astype(np.int64)
    lod = np.log2(np.maximum(s1 / n, s2))
    out = np.zeros((tx.size, 3), np.float32)
    for count in np.unique(n):
        sel = np.flatnonzero(n == count)
        acc = np.zeros((sel.size, 3), np.float32)
        for i in range(count):
            f = (i + 0.5) / count - 0.5
            acc += _sample_mipmapped(levels, tx[sel] + f * major[sel, 0],
                                     ty[sel] + f * major[sel, 1], lod[sel])
        out[sel] = acc / count
    return out
