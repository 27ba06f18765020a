"""The virtual L515's noise model: its parameters and the pure functions that apply them.

Every parameter is documented with its reasoning in ``docs/virtual-l515.md``. In short:

- Gaussian depth noise ``sigma = sqrt(floor^2 + (slope * z)^2 * rho_ref / (rho * cos(theta)))``:
  a LiDAR's range noise is shot-noise limited, the returned power falls as ``rho cos(theta) / z^2``
  and the noise as one over the square root of the power, so it grows linearly with range and
  with ``1 / sqrt(rho cos(theta))``; the floor is the electronics' timing jitter. Defaults give
  1.0 mm at 0.3 m on skin (rho 0.6) at normal incidence, 2.2 mm at 1 m, 18 mm at 9 m.
- Quantisation to the Z16 unit (0.25 mm).
- Flying pixels: a pixel on a depth discontinuity returns, with some probability, a depth mixed
  between the foreground and the background (the pixel's footprint straddles the edge).
- Dropouts: smoothly more likely as the incidence angle approaches grazing and as the
  near-infrared reflectivity falls towards that of dark, absorbing surfaces.
- Range gating: nothing nearer than 0.25 m; the maximum range (9 m at reflectivity 0.95) shrinks
  as ``sqrt(rho)`` because the returned power falls as ``rho / z^2``.
- Colour: Gaussian noise per channel and a slight blur (optics and JPEG-like softness).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np
import numpy.typing as npt

from formats.config import ConfigTable
from rig.l515.modes import DEPTH_UNITS_M, MAX_RANGE_M, MIN_RANGE_M
from simulator.l515.errors import VirtualCameraError
from simulator.l515.frames import DepthNoiseMaps

_MIN_SIGNAL = 0.02
"""Lower clip of ``rho cos(theta)`` in the noise formula (the pixel drops out long before)."""


_NOISE: Final = ConfigTable("", document="depth noise", error=VirtualCameraError)


@dataclass(frozen=True, kw_only=True)
class DepthNoise:
    """Parameters of the depth noise model (see ``docs/virtual-l515.md``)."""

    sigma_floor_m: float = 0.0008
    """Range-independent part of the noise (timing jitter)."""
    sigma_slope: float = 0.002
    """Noise per metre of range at the reference reflectivity and normal incidence."""
    reference_reflectivity: float = 0.6
    """Reflectivity at which ``sigma_slope`` holds (skin in the near infrared)."""
    min_range_m: float = MIN_RANGE_M
    max_range_m: float = MAX_RANGE_M
    max_range_reflectivity: float = 0.95
    """Reflectivity at which ``max_range_m`` is reached; darker surfaces reach less far."""
    grazing_start_deg: float = 70.0
    """Incidence angle (from the normal) above which pixels start to drop out."""
    grazing_full_deg: float = 85.0
    """Incidence angle at which every pixel drops out."""
    dark_full: float = 0.05
    """Reflectivity at or below which every pixel drops out."""
    dark_none: float = 0.15
    """Reflectivity at or above which no pixel drops out for being dark."""
    flying_jump_m: float = 0.02
    """Depth step between neighbouring pixels, beyond what a continuous surface through them
    explains, that makes both pixels edge pixels (candidate flying pixels)."""
    flying_probability: float = 0.5
    """Probability that an edge pixel returns a mixed depth in a given frame."""
    noise_scale: float = 1.0
    """Multiplies the Gaussian noise (0 turns it off; 1 is the model above)."""

    def __post_init__(self) -> None:
        _NOISE.check_range("sigma_floor_m", self.sigma_floor_m, 0.0, 0.1)
        _NOISE.check_range("sigma_slope", self.sigma_slope, 0.0, 0.1)
        _NOISE.check_range("reference_reflectivity", self.reference_reflectivity, 0.01, 1.0)
        _NOISE.check_range("min_range_m", self.min_range_m, 0.0, 10.0)
        _NOISE.check_range("max_range_m", self.max_range_m, self.min_range_m, 16.0)
        _NOISE.check_range("max_range_reflectivity", self.max_range_reflectivity, 0.01, 1.0)
        _NOISE.check_range("grazing_start_deg", self.grazing_start_deg, 0.0, 90.0)
        _NOISE.check_range("grazing_full_deg", self.grazing_full_deg, self.grazing_start_deg, 90.0)
        _NOISE.check_range("dark_full", self.dark_full, 0.0, 1.0)
        _NOISE.check_range("dark_none", self.dark_none, self.dark_full, 1.0)
        _NOISE.check_range("flying_jump_m", self.flying_jump_m, 1e-4, 10.0)
        _NOISE.check_range("flying_probability", self.flying_probability, 0.0, 1.0)
        _NOISE.check_range("noise_scale", self.noise_scale, 0.0, 100.0)

    @classmethod
    def ideal(cls) -> DepthNoise:
        """No noise, no dropouts, no flying pixels: only quantisation and range gating remain."""
        return cls(
            noise_scale=0.0,
            grazing_start_deg=90.0,
            grazing_full_deg=90.0,
            dark_full=0.0,
            dark_none=0.0,
            flying_probability=0.0,
            max_range_reflectivity=0.01,
        )

    def sigma(
        self, z_m: npt.ArrayLike, reflectivity: npt.ArrayLike, cos_incidence: npt.ArrayLike
    ) -> npt.NDArray[np.float64]:
        """Standard deviation of the depth noise (metres) for depth, reflectivity, incidence."""
        z = np.asarray(z_m, dtype=np.float64)
        signal = np.maximum(
            np.asarray(reflectivity, dtype=np.float64) * np.asarray(cos_incidence), _MIN_SIGNAL
        )
        var = self.sigma_floor_m**2 + (self.sigma_slope * z) ** 2 * (
            self.reference_reflectivity / signal
        )
        sigma: npt.NDArray[np.float64] = self.noise_scale * np.sqrt(var)
        return sigma

    def drop_probability(
        self, reflectivity: npt.ArrayLike, cos_incidence: npt.ArrayLike
    ) -> npt.NDArray[np.float64]:
        """Probability that a pixel returns no depth, from its incidence angle and reflectivity."""
        angle = np.degrees(np.arccos(np.clip(np.asarray(cos_incidence, np.float64), 0.0, 1.0)))
        p_angle = _smoothstep(angle, self.grazing_start_deg, self.grazing_full_deg)
        p_dark = 1.0 - _smoothstep(
            np.asarray(reflectivity, np.float64), self.dark_full, self.dark_none
        )
        return 1.0 - (1.0 - p_angle) * (1.0 - p_dark)

    def max_range(self, reflectivity: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Farthest range that returns at each reflectivity: ``max_range_m sqrt(rho / rho_max)``."""
        rho = np.clip(np.asarray(reflectivity, np.float64), 0.0, self.max_range_reflectivity)
        return self.max_range_m * np.sqrt(rho / self.max_range_reflectivity)


@dataclass(frozen=True, kw_only=True)
class ColorNoise:
    """Parameters of the colour image's imperfections."""

    sigma_dn: float = 2.0
    """Gaussian noise per channel, 8-bit digital numbers."""
    blur_sigma_px: float = 0.6
    """Gaussian blur of the clean render (optics and JPEG-like softness); 0 turns it off."""

    def __post_init__(self) -> None:
        _NOISE.check_range("sigma_dn", self.sigma_dn, 0.0, 64.0)
        _NOISE.check_range("blur_sigma_px", self.blur_sigma_px, 0.0, 10.0)


def _smoothstep(x: npt.NDArray[np.float64], edge0: float, edge1: float) -> npt.NDArray[np.float64]:
    """0 below ``edge0``, 1 above ``edge1``, a smooth cubic between (a step when they coincide)."""
    if edge1 <= edge0:
        return (x >= edge1).astype(np.float64)
    s = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def depth_noise_maps(
    model: DepthNoise,
    depth_m: npt.NDArray[np.float32],
    reflectivity: npt.NDArray[np.float32],
    cos_incidence: npt.NDArray[np.float32],
) -> DepthNoiseMaps:
    """The per-pixel noise parameters of a clean depth render (computed once per render)."""
    hit = np.isfinite(depth_m)
    z = np.where(hit, depth_m, np.float32(0.0))
    signal = np.maximum(reflectivity * cos_incidence, np.float32(_MIN_SIGNAL))
    var = np.float32(model.sigma_floor_m**2) + np.square(np.float32(model.sigma_slope) * z) * (
        np.float32(model.reference_reflectivity) / signal
    )
    sigma = np.where(hit, np.float32(model.noise_scale) * np.sqrt(var), np.float32(0.0))
    # Dropout probabilities only where they can be non-zero (grazing or dark pixels).
    cos_start = np.float32(np.cos(np.radians(model.grazing_start_deg)))
    candidates = hit & ((cos_incidence < cos_start) | (reflectivity < model.dark_none))
    cand_index = np.flatnonzero(candidates)
    p_cand = model.drop_probability(
        reflectivity.ravel()[cand_index], cos_incidence.ravel()[cand_index]
    )
    keep = p_cand > 0.0
    rho = np.clip(reflectivity, np.float32(0.0), np.float32(model.max_range_reflectivity))
    max_range = np.where(
        hit,
        np.float32(model.max_range_m) * np.sqrt(rho / np.float32(model.max_range_reflectivity)),
        np.float32(0.0),
    )

    # Depth discontinuities between two surfaces that both return (a miss is not a background).
    # Inverse depth is affine in the pixel coordinates on any plane, so its second difference
    # vanishes on steep but continuous surfaces and equals the jump (times 1/z^2) at a step.
    flying_index = _discontinuities(z, hit, model.flying_jump_m)
    if model.flying_probability <= 0.0:
        flying_index = np.empty(0, np.int64)
    kernel = np.ones((3, 3), np.uint8)
    near = cv2.erode(np.where(hit, z, np.float32(np.inf)), kernel).ravel()[flying_index]
    far = cv2.dilate(np.where(hit, z, np.float32(-np.inf)), kernel).ravel()[flying_index]
    return DepthNoiseMaps(
        depth0_m=z.astype(np.float32),
        sigma_m=sigma.astype(np.float32),
        drop_index=cand_index[keep].astype(np.int64),
        drop_probability=p_cand[keep].astype(np.float32),
        flying_index=flying_index.astype(np.int64),
        flying_near_m=near.astype(np.float32),
        flying_far_m=far.astype(np.float32),
        max_range_m=max_range,
    )


def _discontinuities(
    z: npt.NDArray[np.float32], hit: npt.NDArray[np.bool_], jump_m: float
) -> npt.NDArray[np.int64]:
    """Flat indices of pixels next to a depth step larger than ``jump_m`` (both sides)."""
    w = np.where(hit, 1.0 / np.where(hit, z, np.float32(1.0)), np.float32(np.nan))
    step = np.zeros(z.shape, np.float32)
    with np.errstate(invalid="ignore"):
        du = np.abs(w[:, :-2] - 2.0 * w[:, 1:-1] + w[:, 2:])
        dv = np.abs(w[:-2, :] - 2.0 * w[1:-1, :] + w[2:, :])
    step[:, 1:-1] = np.nan_to_num(du, nan=0.0)
    np.maximum(step[1:-1, :], np.nan_to_num(dv, nan=0.0), out=step[1:-1, :])
    with np.errstate(invalid="ignore"):
        edge = hit & (step * z * z > jump_m)
    return np.flatnonzero(edge).astype(np.int64)


class NoisePool:
    """A bank of standard-normal samples from which each frame takes a randomly placed window.

    Drawing 786,432 fresh Gaussian samples costs about 10 ms, a third of a frame period; a window
    at a random offset into a bank four frames long costs nothing and gives every pixel a new,
    independent sample in each frame (two frames share a value only at pixels whose offsets differ
    by exactly the window shift, which no per-pixel statistic sees). See ``docs/virtual-l515.md``.
    """

    def __init__(self, size: int, rng: np.random.Generator, *, frames: int = 4) -> None:
        self.size = size
        self._bank = rng.standard_normal(size * frames + 1, dtype=np.float32)

    def window(self, rng: np.random.Generator) -> npt.NDArray[np.float32]:
        """``size`` standard-normal samples (a view into the bank; do not modify it)."""
        offset = int(rng.integers(0, self._bank.size - self.size))
        return self._bank[offset : offset + self.size]


def apply_depth_noise(
    model: DepthNoise,
    *,
    z_m: npt.NDArray[np.float32],
    maps: DepthNoiseMaps,
    gaussian: npt.NDArray[np.float32],
    rng: np.random.Generator,
    units_m: float = DEPTH_UNITS_M,
) -> npt.NDArray[np.uint16]:
    """One noisy Z16 depth image from a (possibly breathing-adjusted) clean depth ``z_m``.

    Parameters
    ----------
    model : DepthNoise
        The noise parameters (range gating).
    z_m : ndarray, shape (H, W), float32
        Clean depth in metres, 0 where nothing is hit (``maps.depth0_m``, possibly
        breathing-adjusted). Not modified.
    maps : DepthNoiseMaps
        The render's per-pixel noise parameters.
    gaussian : ndarray, shape (P,), float32
        Standard-normal samples, one per pixel (e.g. a :class:`NoisePool` window).
    rng : numpy.random.Generator
        For dropouts and flying pixels.
    units_m : float
        Metres per Z16 count.

    """
    shape = z_m.shape
    z = z_m.ravel()
    noisy = gaussian * maps.sigma_m.ravel()
    noisy += z
    if maps.flying_index.size:
        chosen = rng.random(maps.flying_index.size, dtype=np.float32) < model.flying_probability
        idx = maps.flying_index[chosen]
        alpha = rng.random(idx.size, dtype=np.float32)
        near = maps.flying_near_m[chosen]
        far = maps.flying_far_m[chosen]
        # A mixed return keeps the pixel's own Gaussian noise; the breathing offset of a pixel
        # that is anyway a mixture of two surfaces is not worth carrying over.
        noisy[idx] = near + alpha * (far - near) + (noisy[idx] - z[idx])
    # A miss has max_range 0, so it fails the range gate like anything out of range.
    invalid = noisy < np.float32(model.min_range_m)
    invalid |= noisy > maps.max_range_m.ravel()
    if maps.drop_index.size:
        dropped = rng.random(maps.drop_index.size, dtype=np.float32) < maps.drop_probability
        invalid[maps.drop_index[dropped]] = True
    noisy *= np.float32(1.0 / units_m)
    np.rint(noisy, out=noisy)
    np.copyto(noisy, np.float32(0.0), where=invalid)
    # max_range_m <= 16 m keeps every count below 65535.
    out: npt.NDArray[np.uint16] = noisy.astype(np.uint16).reshape(shape)
    return out
