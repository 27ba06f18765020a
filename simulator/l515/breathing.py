"""Breathing applied to a clean render without raycasting again (first-order, per pixel).

The clean render shows the rest-pose scene. For a delivered frame at time ``t`` the scene's
displacement field ``d(p, t)`` is evaluated at the render's own surface points on a coarse grid
(every ``step`` pixels; the field is smooth over centimetres, so bilinear upsampling costs well
under 0.1 mm) and applied:

- **Depth**: the surface near a pixel is locally a plane through ``p`` with normal ``n``; moved by
  ``d`` it meets the pixel's ray ``r`` (scaled to z = 1) at depth ``z + (n . d) / (n . r)``. Exact
  for a planar patch in uniform motion; the errors are second order: the field's gradient times
  the tangential slide of the hit point (breathing varies by ~5 mm over ~10 cm, so <= 0.05 x a few
  mm = 0.25 mm worst case) and the curvature term ``s^2 / 2R`` (s a few mm, R >= 10 cm: < 0.1 mm).
  ``n . r`` is clipped away from zero near grazing incidence, where such pixels mostly drop out.
  Silhouettes do not move (a breathing chest's outline shifts by at most the displacement).
- **Colour**: each surface point moves in the image by the projection of ``d``; the image is
  resampled with the inverse of that flow, approximated by the flow at the destination pixel
  (error: flow gradient x flow, < 1 px for a 5 mm displacement at 0.3 m).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from formats.camera import CameraIntrinsics
    from formats.geometry import Matrix
    from simulator.scene import DisplacementField

_MIN_RAY_DOT = 0.2
"""Lower bound of |n . r| (relative to |r|) in the depth update: about 78 degrees of incidence."""


def _coarse_grid(height: int, width: int, step: int) -> tuple[npt.NDArray[np.int64], ...]:
    """Pixel rows/cols sampled so that ``cv2.resize`` of the coarse grid lines up with them."""
    h = max(1, -(-height // step))
    w = max(1, -(-width // step))
    rows = np.clip(np.rint((np.arange(h) + 0.5) * height / h - 0.5), 0, height - 1).astype(np.int64)
    cols = np.clip(np.rint((np.arange(w) + 0.5) * width / w - 0.5), 0, width - 1).astype(np.int64)
    return rows, cols


def _displacement_on_grid(
    z: npt.NDArray[np.float32],
    *,
    rays: npt.NDArray[np.float32],
    T_base_cam: Matrix,
    field: DisplacementField,
    t_s: float,
    step: int,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Coarse grid of camera-frame points (h, w, 3) and their displacement in the camera frame."""
    height, width = z.shape
    rows, cols = _coarse_grid(height, width, step)
    zc = z[np.ix_(rows, cols)]
    rc = rays.reshape(height, width, 3)[np.ix_(rows, cols)]
    points = rc * np.nan_to_num(zc, nan=0.0)[..., None]
    valid = np.isfinite(zc)
    R = T_base_cam[:3, :3]
    d_cam = np.zeros(points.shape, np.float32)
    if np.any(valid):
        p_base = points[valid].astype(np.float64) @ R.T + T_base_cam[:3, 3]
        d_base = np.asarray(field.displacement(p_base, t_s), dtype=np.float64)
        d_cam[valid] = (d_base @ R).astype(np.float32)
    return points.astype(np.float32), d_cam


def depth_gains(
    normal: npt.NDArray[np.float32],
    cos_incidence: npt.NDArray[np.float32],
    rays: npt.NDArray[np.float32],
) -> npt.NDArray[np.float32]:
    """Per-pixel factors ``g`` with depth change ``g . d`` for a displacement ``d``, (3, H, W).

    ``g = n / (n . r)``: the plane update ``(n . d) / (n . r)`` split so that a derived frame
    costs three multiply-adds per pixel. ``n`` faces the camera, so ``n . r = -cos |r|``; it is
    kept away from 0 near grazing incidence.

    Parameters
    ----------
    normal : ndarray, shape (H, W, 3), float32
        Unit normals in the depth optical frame facing the camera.
    cos_incidence : ndarray, shape (H, W), float32
        ``-n . r / |r|`` per pixel.
    rays : ndarray, shape (H*W, 3), float32
        Pixel rays scaled to z = 1 (:func:`simulator.l515.raycast.pixel_rays`).

    """
    height, width = cos_incidence.shape
    ray_norm = np.linalg.norm(rays, axis=1).reshape(height, width).astype(np.float32)
    n_dot_r = -np.maximum(cos_incidence, np.float32(_MIN_RAY_DOT)) * ray_norm
    gains: npt.NDArray[np.float32] = np.ascontiguousarray(
        np.moveaxis(normal, -1, 0) / n_dot_r, dtype=np.float32
    )
    return gains


def _offset_from(
    d_coarse: npt.NDArray[np.float32], gains: npt.NDArray[np.float32], width: int, height: int
) -> npt.NDArray[np.float32]:
    """Full-resolution depth change ``g . d`` from a coarse displacement grid."""
    offset = np.empty((height, width), np.float32)
    term = np.empty((height, width), np.float32)
    for c in range(3):
        plane = np.ascontiguousarray(d_coarse[..., c])
        up = cv2.resize(plane, (width, height), interpolation=cv2.INTER_LINEAR)
        np.multiply(gains[c], up, out=offset if c == 0 else term)
        if c:
            offset += term
    return offset


def _flow(
    points: npt.NDArray[np.float32],
    d: npt.NDArray[np.float32],
    intrinsics: CameraIntrinsics,
    width: int,
    height: int,
) -> npt.NDArray[np.float32]:
    """Full-resolution image motion (H, W, 2) of coarse points moved by ``d``."""
    moved = points + d
    with np.errstate(divide="ignore", invalid="ignore"):
        flow_u = intrinsics.fx * (moved[..., 0] / moved[..., 2] - points[..., 0] / points[..., 2])
        flow_v = intrinsics.fy * (moved[..., 1] / moved[..., 2] - points[..., 1] / points[..., 2])
    flow = np.nan_to_num(np.stack([flow_u, flow_v], axis=2), nan=0.0, posinf=0.0, neginf=0.0)
    full = cv2.resize(flow.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
    return np.asarray(full, dtype=np.float32)


def identity_grid(width: int, height: int) -> npt.NDArray[np.float32]:
    """Column and row index of every pixel, (H, W, 2) float32: the identity remap."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    return np.ascontiguousarray(np.stack([u, v], axis=2))


class _Reference:
    """One render's breathing response to the displacement seen at a reference time."""

    def __init__(self, render_id: int, gains: npt.NDArray[np.float32]) -> None:
        self.render_id = render_id
        self.gains = gains
        self.joined: npt.NDArray[np.float32] | None = None
        """Both coarse reference displacement grids, flattened."""
        self.joined_sq = 0.0
        self.flow_peak = 0.0
        self.dz: npt.NDArray[np.float32] | None = None
        self.flow: npt.NDArray[np.float32] | None = None


_REFERENCE_MIN_M = 1e-5
"""A displacement must reach 10 um somewhere to serve as the separable reference."""
_SEPARABLE_TOLERANCE = 1e-5
"""Largest deviation from proportionality, relative to the peak displacement (50 nm at 5 mm;
float32 grids round at 6e-8), for which the reference response is reused."""


_STILL_IMAGE_PX = 0.02
"""Image motion below which the colour image is not resampled (a 1/50 px shift is invisible)."""


class BreathingUpdate:
    """Applies a displacement field to one camera's clean frames, frame after frame.

    Breathing fields are usually separable, ``d(p, t) = a(p) w(t)`` (a shape times a waveform).
    The field is evaluated on the coarse grids every frame (about 1 ms); when it is proportional
    (to 1e-5 of its peak) to the displacement already worked out for this render, the
    full-resolution depth change and image motion are that reference's, scaled: one multiply
    instead of the whole update. The depth update is linear in ``d``, so this is exact; the
    image motion is linearised in the displacement (error: flow x |d| / z, 0.25 px for 5 mm at
    0.3 m). Fields that are not separable take the full path every frame.
    """

    def __init__(
        self,
        *,
        depth_rays: npt.NDArray[np.float32],
        color_rays: npt.NDArray[np.float32],
        color_intrinsics: CameraIntrinsics,
        step: int = 8,
    ) -> None:
        self._depth_rays = depth_rays
        self._color_rays = color_rays
        self._color = color_intrinsics
        self._step = step
        self._grid = identity_grid(color_intrinsics.width, color_intrinsics.height)
        self._ref: _Reference | None = None
        self.reused = 0
        """Frames that took the separable shortcut."""

    def __call__(
        self,
        *,
        render_id: int,
        depth_m: npt.NDArray[np.float32],
        normal_depth: npt.NDArray[np.float32],
        cos_incidence: npt.NDArray[np.float32],
        color_depth_m: npt.NDArray[np.float32],
        T_base_depth: Matrix,
        T_base_color: Matrix,
        field: DisplacementField,
        t_s: float,
    ) -> tuple[npt.NDArray[np.float32] | None, npt.NDArray[np.float32] | None]:
        """Depth change (H, W) and colour remap map (Hc, Wc, 2) at ``t_s``; None for no motion."""
        ref = self._ref
        if ref is None or ref.render_id != render_id:
            gains = depth_gains(normal_depth, cos_incidence, self._depth_rays)
            ref = self._ref = _Reference(render_id, gains)
        _, d_depth = _displacement_on_grid(
            depth_m,
            rays=self._depth_rays,
            T_base_cam=T_base_depth,
            field=field,
            t_s=t_s,
            step=self._step,
        )
        points, d_color = _displacement_on_grid(
            color_depth_m,
            rays=self._color_rays,
            T_base_cam=T_base_color,
            field=field,
            t_s=t_s,
            step=self._step,
        )
        peak = max(float(np.abs(d_depth).max(initial=0.0)), float(np.abs(d_color).max(initial=0.0)))
        if peak == 0.0:
            return None, None
        scale = self._proportion(ref, d_depth, d_color)
        if scale is not None and ref.dz is not None and ref.flow is not None:
            self.reused += 1
            dz_now: npt.NDArray[np.float32] = np.float32(scale) * ref.dz
            if abs(scale) * ref.flow_peak < _STILL_IMAGE_PX:
                return dz_now, None
            xy: npt.NDArray[np.float32] = self._grid - np.float32(scale) * ref.flow
            return dz_now, xy
        height, width = depth_m.shape
        dz = _offset_from(d_depth, ref.gains, width, height)
        flow = _flow(points, d_color, self._color, self._color.width, self._color.height)
        if ref.dz is None and peak >= _REFERENCE_MIN_M:
            ref.joined = np.concatenate([d_depth.ravel(), d_color.ravel()])
            ref.joined_sq = float(ref.joined.astype(np.float64) @ ref.joined.astype(np.float64))
            ref.dz, ref.flow = dz, flow
            ref.flow_peak = float(np.abs(flow).max())
        return dz, self._grid - flow

    @staticmethod
    def _proportion(
        ref: _Reference, d_depth: npt.NDArray[np.float32], d_color: npt.NDArray[np.float32]
    ) -> float | None:
        """``s`` with ``d = s * d_ref`` on both grids (within tolerance), else None."""
        if ref.joined is None:
            return None
        b = np.concatenate([d_depth.ravel(), d_color.ravel()])
        scale = float(ref.joined @ b) / ref.joined_sq
        deviation = float(np.abs(b - np.float32(scale) * ref.joined).max())
        if deviation > _SEPARABLE_TOLERANCE * float(np.abs(b).max()):
            return None
        return scale
