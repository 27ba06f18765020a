"""Clean renders of the virtual L515: depth in the depth sensor's frame, colour in the colour one's.

Each sensor casts its own rays (its own intrinsics and pose: ``T_base_color = T_base_depth @
inv(T_color_depth)``), so depth and colour disagree exactly as a real unit's do and only the
extrinsic brings them together. Colour is vertex colour (or a quad's image) times simple lighting:
a ring light at the camera (Lambertian, so the relief of the chest shows like in a real image)
plus ambient, no shadows, with auto-exposure assumed (no inverse-square falloff), then blurred
slightly. Depth keeps what the noise model needs (normal, incidence, reflectivity).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import cv2
import numpy as np
import numpy.typing as npt

from formats.geometry import Matrix, check_transform, invert
from simulator.l515.errors import VirtualCameraError
from simulator.l515.frames import CleanFrame, DepthNoiseMaps
from simulator.l515.noise import ColorNoise, DepthNoise, depth_noise_maps
from simulator.l515.raycast import RaycastScene, linear_to_srgb, pixel_rays

if TYPE_CHECKING:
    from collections.abc import Sequence

    from formats.camera import CameraModel
    from simulator.scene import SceneMesh, TexturedQuad

_LUT_SIZE = 4096
_LINEAR_TO_SRGB8 = np.rint(linear_to_srgb(np.arange(_LUT_SIZE) / (_LUT_SIZE - 1)) * 255).astype(
    np.uint8
)


@dataclass(frozen=True, kw_only=True)
class Lighting:
    """Light of the colour render, in multiples of the albedo (1.0 = white paper looks white)."""

    ambient: float = 0.3
    """Uniform light from every direction."""
    ring: float = 0.75
    """Ring light around the lens: contributes ``ring * cos(incidence)``."""
    background_srgb: tuple[float, float, float] = (0.05, 0.05, 0.06)
    """What rays that hit nothing see (RGB)."""

    def __post_init__(self) -> None:
        if not (0.0 <= self.ambient <= 4.0 and 0.0 <= self.ring <= 4.0):
            raise VirtualCameraError(
                f"lighting ambient={self.ambient}, ring={self.ring} must lie in [0, 4]"
            )


def _inverse_norm(v: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
    """1 / |ray| per pixel: rotation-invariant, so cached per camera."""
    inv: npt.NDArray[np.float32] = (1.0 / np.linalg.norm(v, axis=1)).astype(np.float32)
    return inv


class L515Renderer:
    """Renders clean depth + colour pairs of one scene with one camera model.

    Parameters
    ----------
    scene : SceneMesh
        The mesh in ``base`` (its Open3D BVH is built once, at the first render).
    camera : CameraModel
        Intrinsics of both sensors and the depth-to-colour extrinsic.
    quads : sequence of TexturedQuad
        Calibration boards and other flat images, sampled exactly per pixel.
    depth_noise : DepthNoise
        Used to precompute the per-pixel noise maps of each render.
    color_noise : ColorNoise
        Its blur is applied to the clean colour image.
    lighting : Lighting
        Ambient and ring light.
    threads : int
        Threads Open3D casts with (0: all cores).

    """

    def __init__(
        self,
        scene: SceneMesh,
        camera: CameraModel,
        *,
        quads: Sequence[TexturedQuad] = (),
        depth_noise: DepthNoise | None = None,
        color_noise: ColorNoise | None = None,
        lighting: Lighting | None = None,
        threads: int = 0,
    ) -> None:
        self.camera = camera
        self.threads = threads
        self.depth_noise = depth_noise or DepthNoise()
        self.color_noise = color_noise or ColorNoise()
        self.lighting = lighting or Lighting()
        self.mesh = scene
        self.quads = tuple(quads)
        self._scene: RaycastScene | None = None
        self.depth_rays = pixel_rays(camera.depth)
        self.color_rays = pixel_rays(camera.color)
        self._depth_inv_norm = _inverse_norm(self.depth_rays)
        self._color_inv_norm = _inverse_norm(self.color_rays)
        self._background = np.rint(np.asarray(self.lighting.background_srgb[::-1]) * 255.0).astype(
            np.uint8
        )
        self._T_depth_color = invert(camera.depth_to_color.T_color_depth)
        self._renders = 0

    @property
    def scene(self) -> RaycastScene:
        """The raycasting structure, built on first use.

        A renderer that only provides rays for deriving frames (as in the process that delivers
        them while a child process renders) never pays for the BVH.
        """
        if self._scene is None:
            self._scene = RaycastScene(self.mesh, self.quads, threads=self.threads)
        return self._scene

    def render(
        self,
        T_base_depth: npt.ArrayLike,
        *,
        stamp_ns: int | None = None,
        render_id: int | None = None,
    ) -> CleanFrame:
        """Render the scene from the depth sensor's pose ``T_base_depth``.

        Parameters
        ----------
        T_base_depth : array_like, shape (4, 4)
            Pose of ``camera_depth_optical_frame`` in ``base`` (x right, y down, z forward).
        stamp_ns : int, optional
            Host time at which this pose was sampled; defaults to now.
        render_id : int, optional
            Identifier to give the render; defaults to counting this renderer's renders from 1.

        """
        started = time.perf_counter()
        stamp = time.time_ns() if stamp_ns is None else stamp_ns
        T_depth = check_transform(T_base_depth, name="T_base_depth")
        T_color = T_depth @ self._T_depth_color
        depth = self._render_depth(T_depth)
        color_bgr, color_depth = self._render_color(T_color)
        self._renders += 1
        return CleanFrame(
            render_id=self._renders if render_id is None else render_id,
            stamp_ns=stamp,
            render_s=time.perf_counter() - started,
            T_base_depth=T_depth,
            T_base_color=T_color,
            color_bgr=color_bgr,
            color_depth_m=color_depth,
            **depth._asdict(),
        )

    def _render_depth(self, T: Matrix) -> _DepthRender:
        intr = self.camera.depth
        shape = (intr.height, intr.width)
        R = T[:3, :3].astype(np.float32)
        dirs = self.depth_rays @ R.T
        hits = self.scene.cast(T[:3, 3], dirs, attribute="reflectivity", focal_px=intr.fx)
        z = np.where(hits.hit, hits.t, np.float32(np.nan)).reshape(shape)
        dot = np.einsum("pc,pc->p", hits.normal, dirs)
        # Channel-first storage, (H, W, 3) view: per-pixel dot products in derive() then run
        # on contiguous planes. Normals face the camera (a mesh that is not watertight shows
        # its inside too).
        planar = np.ascontiguousarray((hits.normal @ R).T)
        planar *= np.where(dot > 0.0, np.float32(-1.0), np.float32(1.0))
        planar = planar.reshape(3, *shape)
        cos_inc = (np.abs(dot) * self._depth_inv_norm).reshape(shape)
        refl = hits.attributes[:, 0].reshape(shape)
        return _DepthRender(
            depth_m=z,
            normal_depth=np.moveaxis(planar, 0, -1),
            cos_incidence=cos_inc,
            reflectivity=refl,
            noise=depth_noise_maps(self.depth_noise, z, refl, cos_inc),
        )

    def _render_color(self, T: Matrix) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]:
        intr = self.camera.color
        shape = (intr.height, intr.width)
        R = T[:3, :3].astype(np.float32)
        dirs = self.color_rays @ R.T
        hits = self.scene.cast(T[:3, 3], dirs, attribute="albedo", focal_px=intr.fx)
        cos_l = np.abs(np.einsum("pc,pc->p", hits.normal, dirs))
        cos_l *= self._color_inv_norm
        shade = np.float32(self.lighting.ambient) + np.float32(self.lighting.ring) * cos_l
        shade *= np.float32(_LUT_SIZE - 1)
        linear = hits.attributes  # BGR, linear light; scaled in place to LUT indices
        linear *= shade[:, None]
        linear += np.float32(0.5)
        np.clip(linear, 0.0, np.float32(_LUT_SIZE - 1), out=linear)
        image = _LINEAR_TO_SRGB8[linear.astype(np.uint16)]
        image[~hits.hit] = self._background
        bgr = image.reshape(*shape, 3)
        if self.color_noise.blur_sigma_px > 0.0:
            bgr = np.asarray(
                cv2.GaussianBlur(bgr, (0, 0), self.color_noise.blur_sigma_px), dtype=np.uint8
            )
        depth = np.where(hits.hit, hits.t, np.float32(np.nan)).reshape(shape)
        return bgr, depth


class _DepthRender(NamedTuple):
    depth_m: npt.NDArray[np.float32]
    normal_depth: npt.NDArray[np.float32]
    cos_incidence: npt.NDArray[np.float32]
    reflectivity: npt.NDArray[np.float32]
    noise: DepthNoiseMaps
