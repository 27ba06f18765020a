"""The default landmark cue: compact dark blobs in the colour image, at several scales.

Every landmark, with or without a sticker, is a compact spot darker than the skin around it
(:mod:`processing.landmarks.darkness`). Dark spots are found as maxima of the scale-normalised
Laplacian of Gaussian of the darkness map over position and scale (a blob of radius ``r``
answers most strongly at ``sigma = r / sqrt(2)``, at its centre of symmetry — also for a ring or a
cross sticker, whose dark mass is centred on the landmark). Then:

* **Elongated responses are dropped**: the Hessian's eigenvalue ratio tells a blob (ratio near 1;
  a circle seen at 70 degrees still gives about 0.3) from a ridge (ratio near 0) — the dark band of
  shading along the body's outline, a skin fold, the shadow under a breast.
* **Blobs cut by the image border are dropped**: their centre would be biased inwards.
* Positions are refined to sub-pixel with a parabola through the response.

Physical size priors are applied later, once the blob is lifted to 3-D and its radius is known
in millimetres (:mod:`processing.landmarks.detect`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

FloatImage = npt.NDArray[np.float32]

WORK_SCALE = 0.5
"""Blob search resolution relative to the colour image (a 3.5 mm dot is still 5 px wide)."""

DEFAULT_RADII_PX = (6.0, 8.0, 10.5, 14.0, 18.5, 24.5, 32.0)
"""Blob radii searched, pixels at :data:`WORK_SCALE`: 3.5 mm at 0.25 m to about 30 mm at
0.45 m with the L515's 1280x720 colour intrinsics (fx ~914 px), i.e. markers, navels and
areolae from every scan height."""


@dataclass(frozen=True, kw_only=True)
class Blob:
    """A dark blob in one colour image (full-resolution pixel coordinates).

    Attributes
    ----------
    u, v : float
        Centre, sub-pixel.
    radius_px : float
        Radius of the best-answering scale.
    response : float
        Scale-normalised LoG response of the darkness map (about 0.7 x the log-contrast of a
        uniform disc).
    roundness : float
        Hessian eigenvalue ratio in (0, 1]: 1 for a circle, near 0 for a ridge.
    contrast : float
        Mean darkness (log ratio) within half the radius.

    """

    u: float
    v: float
    radius_px: float
    response: float
    roundness: float
    contrast: float


def _subpixel(row: FloatImage, i: int) -> float:
    """Offset in (-0.5, 0.5) of a parabola's apex through ``row[i-1:i+2]``."""
    if i <= 0 or i >= len(row) - 1:
        return 0.0
    a, b, c = float(row[i - 1]), float(row[i]), float(row[i + 1])
    den = a - 2.0 * b + c
    if den >= 0.0:
        return 0.0
    return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))


MIN_LEVEL_SIGMA_PX = 2.0
"""A scale is computed on the coarsest pyramid level where its sigma still spans this many
pixels (finite differences need a couple of pixels per sigma)."""


def _scale_space(image: FloatImage, radii_px: tuple[float, ...]) -> list[FloatImage]:
    """Scale-normalised ``-LoG`` responses of ``image``, one per radius, at its size.

    Large scales are computed on a box-downsampled pyramid and brought back to ``image``'s size
    by bilinear interpolation (both resizes use OpenCV's pixel-centre convention, so the maps stay
    aligned): a sigma of 30 px costs as much as one of 4 px, where blurring the full image with it
    would cost ~8x more. The box filter's own blur (variance 1/4 px^2 per halving at the finer
    level) is taken off the Gaussian applied at each level.
    """
    h, w = image.shape
    levels = [(image, 1.0, 0.0)]  # (image, downsampling factor, blur variance in its pixels)
    responses: list[FloatImage] = []
    for r in radii_px:
        s = r / np.sqrt(2.0)
        while s / (2.0 * levels[-1][1]) >= MIN_LEVEL_SIGMA_PX and min(levels[-1][0].shape) > 16:
            prev, f, var = levels[-1]
            ph, pw = prev.shape
            down = cv2.resize(
                prev, (max(1, pw // 2), max(1, ph // 2)), interpolation=cv2.INTER_AREA
            )
            levels.append((np.asarray(down, np.float32), f * 2.0, (var + 0.25) / 4.0))
        img, f, var = levels[-1]
        for cand in levels:  # the coarsest level where sigma still spans MIN_LEVEL_SIGMA_PX
            if s / cand[1] >= MIN_LEVEL_SIGMA_PX:
                img, f, var = cand
        sf = s / f
        g = cv2.GaussianBlur(
            img, (0, 0), float(np.sqrt(max(sf * sf - var, 0.25))), borderType=cv2.BORDER_REPLICATE
        )
        lap = cv2.Laplacian(g, cv2.CV_32F, ksize=3, borderType=cv2.BORDER_REPLICATE)
        resp = np.asarray(-lap * np.float32(sf * sf), dtype=np.float32)
        if f > 1.0:
            resp = np.asarray(cv2.resize(resp, (w, h), interpolation=cv2.INTER_LINEAR), np.float32)
        responses.append(np.asarray(resp, dtype=np.float32))
    return responses


def find_blobs(
    darkness: FloatImage,
    *,
    mask: npt.NDArray[np.bool_] | None = None,
    radii_px: tuple[float, ...] = DEFAULT_RADII_PX,
    min_response: float = 0.4,
    min_contrast: float = 0.2,
    min_roundness: float = 0.25,
    max_blobs: int = 24,
) -> list[Blob]:
    """Dark blobs of a darkness map, strongest first.

    Parameters
    ----------
    darkness : ndarray, shape (H, W), float32
        From :func:`processing.landmarks.darkness.darkness_map` (full resolution).
    mask : ndarray of bool, shape (H * WORK_SCALE, W * WORK_SCALE), optional
        Where blobs may be (e.g. where the surface has depth); a blob centre outside is dropped.
    radii_px : tuple of float
        Radii searched, in pixels at :data:`WORK_SCALE`.
    min_response : float
        Weakest LoG response kept. A uniform disc answers with about 0.7x its log-contrast:
        0.4 is a disc ~45 % darker than the skin around it. Areolae (with the nipple inside)
        answer 1.3-1.5, stickers and the navel's dip 1-6; the shading of a breast or a pectoral
        seen from the side, the spots that must not be taken for nipples, stays under 0.3.
    min_contrast : float
        Least mean darkness (log-ratio) within half the blob's radius: 0.2, ~20 % darker. The
        same shading spots reach 0.1-0.17; every landmark exceeds 0.4.
    min_roundness : float
        Smallest Hessian eigenvalue ratio of a blob (0.25: a circle seen at up to ~75 degrees).
    max_blobs : int
        Keep at most this many (strongest).

    """
    h, w = darkness.shape
    hw, hh = max(1, round(w * WORK_SCALE)), max(1, round(h * WORK_SCALE))
    small = np.asarray(cv2.resize(darkness, (hw, hh), interpolation=cv2.INTER_AREA), np.float32)
    responses = _scale_space(small, radii_px)
    best = responses[0].copy()
    scale_of = np.zeros(best.shape, np.int32)
    for k in range(1, len(responses)):
        better = responses[k] > best
        best[better] = responses[k][better]
        scale_of[better] = k
    peak = best >= cv2.dilate(best, np.ones((5, 5), np.uint8))
    peak &= best >= min_response
    if mask is not None:
        peak &= mask
    ys, xs = np.nonzero(peak)
    order = np.argsort(-best[ys, xs])
    blobs: list[Blob] = []
    for j in order[: 4 * max_blobs]:
        y, x = int(ys[j]), int(xs[j])
        r = radii_px[int(scale_of[y, x])]
        if x < r or y < r or x > hw - 1 - r or y > hh - 1 - r:
            continue  # cut by the image border: its centre would be biased inwards
        blob = _refine(small, x, y, r)
        if (
            blob is None
            or blob.roundness < min_roundness
            or blob.response < min_response
            or blob.contrast < min_contrast
        ):
            continue
        blobs.append(blob)
    return _suppress(blobs)[:max_blobs]


def _refine(small: FloatImage, x: int, y: int, r: float) -> Blob | None:
    """Position, response and roundness of a candidate, recomputed at full work resolution.

    The scale space's coarse levels locate a blob only to their own pixel; here its scale is
    applied to a window of the work image around it (3 sigma plus margin: the window's edges do
    not reach the centre) and the peak is found to sub-pixel with parabolas.
    """
    hh, hw = small.shape
    s = r / np.sqrt(2.0)
    half = int(np.ceil(3.0 * s)) + 3
    x0, y0 = max(0, x - half), max(0, y - half)
    crop = small[y0 : min(hh, y + half + 1), max(0, x - half) : min(hw, x + half + 1)]
    g = cv2.GaussianBlur(crop, (0, 0), s, borderType=cv2.BORDER_REPLICATE)
    resp = -cv2.Laplacian(g, cv2.CV_32F, ksize=3, borderType=cv2.BORDER_REPLICATE) * (s * s)
    # The refined peak lies within a coarse pixel or two of the candidate.
    cy, cx = y - y0, x - x0
    reach = max(2, round(s / MIN_LEVEL_SIGMA_PX))
    wy0, wx0 = max(1, cy - reach), max(1, cx - reach)
    win = resp[
        wy0 : min(resp.shape[0] - 1, cy + reach + 1), wx0 : min(resp.shape[1] - 1, cx + reach + 1)
    ]
    if win.size == 0:
        return None
    iy, ix = np.unravel_index(int(np.argmax(win)), win.shape)
    py, px = int(iy) + wy0, int(ix) + wx0
    dxx = float(g[py, px + 1] - 2.0 * g[py, px] + g[py, px - 1])
    dyy = float(g[py + 1, px] - 2.0 * g[py, px] + g[py - 1, px])
    dxy = 0.25 * float(
        g[py + 1, px + 1] - g[py + 1, px - 1] - g[py - 1, px + 1] + g[py - 1, px - 1]
    )
    tr, det = dxx + dyy, dxx * dyy - dxy * dxy
    disc = max(tr * tr / 4.0 - det, 0.0) ** 0.5
    l1, l2 = tr / 2.0 - disc, tr / 2.0 + disc  # l1 <= l2; a dark blob has both < 0
    if l1 >= 0.0 or l2 >= 0.0:
        return None
    dx = _subpixel(resp[py, :], px)
    dy = _subpixel(resp[:, px], py)
    rr = max(1, round(r / 2.0))
    patch = crop[max(0, py - rr) : py + rr + 1, max(0, px - rr) : px + rr + 1]
    return Blob(
        u=(x0 + px + dx + 0.5) / WORK_SCALE - 0.5,
        v=(y0 + py + dy + 0.5) / WORK_SCALE - 0.5,
        radius_px=r / WORK_SCALE,
        response=float(resp[py, px]),
        roundness=float(l2 / l1),
        contrast=float(patch.mean()),
    )


def _suppress(blobs: list[Blob]) -> list[Blob]:
    """Drop blobs whose centre lies inside a stronger one (the same spot at another scale)."""
    kept: list[Blob] = []
    for b in blobs:
        if all(
            (b.u - k.u) ** 2 + (b.v - k.v) ** 2 > (0.8 * max(b.radius_px, k.radius_px)) ** 2
            for k in kept
        ):
            kept.append(b)
    return kept
