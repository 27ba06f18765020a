"""Hand-eye calibration: ``T_tool0_camera`` from a ChArUco board seen from many robot poses.

The camera rides on the flange and the board lies still in ``base``: for every view ``i``,
``T_base_tool0_i @ T_tool0_color @ T_color_board_i = T_base_board`` (the AX = XB problem).

1. **Board pose per view**: ChArUco corners (:mod:`processing.charuco`) and planar PnP with the
   colour intrinsics give ``T_color_board_i``.
2. **Closed-form solutions**: ``cv2.calibrateHandEye`` with each of its methods (Tsai, Park,
   Horaud, Andreff, Daniilidis). Each is scored by the reprojection error it implies when the
   board sits at the average of the board poses the views imply; the best one starts step 3.
3. **Joint refinement**: least squares over ``T_tool0_color`` and ``T_base_board`` (12
   parameters) of every corner's reprojection error in every view, with a Huber loss of 1 px
   (a badly located corner cannot drag the result). This minimises the error that the
   measurements actually have (pixels), where the closed forms minimise algebraic ones.
4. **Uncertainty**: the covariance ``s^2 (J^T J)^-1`` at the optimum (``s^2`` the residual
   variance), propagated to the depth frame's translation and rotation; and a bootstrap over
   views (views resampled with replacement and refined again), which also captures errors that
   are shared within a view. Both are reported; the bootstrap is the one to quote.

The result is the *depth* optical frame's pose, as ``T_tool0_camera`` is defined throughout:
``T_tool0_camera = T_tool0_color @ T_color_depth`` with the camera's recorded extrinsic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from formats.geometry import (
    Matrix,
    invert,
    make_transform,
    matrix_to_rotvec,
    rotation_angle,
    rotvec_to_matrix,
)
from formats.progress import ProgressCallback, no_progress
from processing.charuco import Detection, board_pose, project
from processing.errors import ProcessingError

if TYPE_CHECKING:
    from formats.calibration_target import CharucoTarget
    from formats.camera import CameraModel

FloatArray = npt.NDArray[np.float64]

METHODS: dict[str, int] = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
"""OpenCV's closed-form hand-eye methods, by name."""
MIN_VIEWS = 6
"""Fewest views with the board: calibrateHandEye needs 3, a trustworthy result twice that."""
MAX_VIEW_RMS_PX = 2.0
"""A view whose own PnP leaves more than this is a misdetection (corners ~0.1 px otherwise)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class BoardView:
    """One calibration pose: the flange pose and the board's corners in the colour image."""

    index: int
    label: str
    T_base_tool0: Matrix
    detection: Detection


@dataclass(frozen=True, kw_only=True)
class MethodResult:
    """One closed-form solution and how it scores."""

    name: str
    T_tool0_camera: Matrix
    reprojection_rms_px: float
    """RMS over all corners with the board at the mean of the poses the views imply."""
    translation_from_final_mm: float
    rotation_from_final_deg: float


@dataclass(frozen=True, kw_only=True)
class ViewResidual:
    """A view's fit after refinement."""

    index: int
    label: str
    corners: int
    pnp_rms_px: float
    """The view's own PnP residual (board pose free)."""
    refined_rms_px: float
    """Residual with the refined hand-eye and board pose (what the calibration explains)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class HandEyeResult:
    """The calibration, its residuals and its uncertainty.

    Attributes
    ----------
    T_tool0_camera : ndarray, shape (4, 4)
        Depth optical frame in ``tool0`` (what sessions and rig configs store).
    T_tool0_color : ndarray, shape (4, 4)
        Colour optical frame in ``tool0`` (what the board was seen with).
    T_base_board : ndarray, shape (4, 4)
        The board's pose in ``base`` (a by-product).
    rms_px : float
        Reprojection RMS over every corner after refinement.
    sigma_translation_mm, sigma_rotation_deg : ndarray, shape (3,)
        1-sigma per axis (``tool0`` axes for translation; rotation-vector components) from the
        Jacobian at the optimum.
    bootstrap_translation_mm, bootstrap_rotation_deg : float
        1-sigma (RMS over resamples) of the translation and rotation differences from the
        estimate when views are resampled.
    methods : tuple of MethodResult
        The closed-form solutions compared.
    initial_method : str
        The one the refinement started from.
    views : tuple of ViewResidual
        Per view.
    dropped : tuple of str
        Views left out and why.

    """

    T_tool0_camera: Matrix
    T_tool0_color: Matrix
    T_base_board: Matrix
    rms_px: float
    sigma_translation_mm: FloatArray
    sigma_rotation_deg: FloatArray
    bootstrap_translation_mm: float
    bootstrap_rotation_deg: float
    methods: tuple[MethodResult, ...]
    initial_method: str
    views: tuple[ViewResidual, ...]
    dropped: tuple[str, ...] = field(default_factory=tuple)
    bootstrap_samples: int = 0


def _perturb(T: Matrix, delta: FloatArray) -> Matrix:
    """``T @ exp(delta)`` with ``delta = (rotation vector, translation)`` in T's own frame."""
    return T @ make_transform(rotvec_to_matrix(delta[:3]), delta[3:])


def _mean_pose(poses: list[Matrix]) -> Matrix:
    """Chordal mean of rigid transforms (rotation by SVD projection of the mean matrix)."""
    R = np.mean([T[:3, :3] for T in poses], axis=0)
    U, _, Vt = np.linalg.svd(R)
    Rm = U @ np.diag([1.0, 1.0, float(np.linalg.det(U @ Vt))]) @ Vt
    return make_transform(Rm, np.mean([T[:3, 3] for T in poses], axis=0))


class _Problem:
    """The reprojection least-squares problem over (hand-eye, board pose)."""

    def __init__(self, views: list[BoardView], target: CharucoTarget, K: FloatArray) -> None:
        self.views = views
        self.K = K
        corners = target.corner_points()
        self.obj = [corners[v.detection.ids] for v in views]
        self.img = [v.detection.pixels for v in views]

    def residuals(self, X: Matrix, B: Matrix, subset: list[int] | None = None) -> FloatArray:
        parts = []
        for i in subset if subset is not None else range(len(self.views)):
            T_color_board = invert(X) @ invert(self.views[i].T_base_tool0) @ B
            parts.append((project(T_color_board, self.obj[i], self.K) - self.img[i]).ravel())
        return np.concatenate(parts)

    def refine(
        self, X0: Matrix, B0: Matrix, subset: list[int] | None = None
    ) -> tuple[Matrix, Matrix, FloatArray, FloatArray]:
        def f(x: FloatArray) -> FloatArray:
            return self.residuals(_perturb(X0, x[:6]), _perturb(B0, x[6:]), subset)

        sol = least_squares(f, np.zeros(12), loss="huber", f_scale=1.0, x_scale="jac")
        return _perturb(X0, sol.x[:6]), _perturb(B0, sol.x[6:]), sol.fun, sol.jac


def _closed_forms(views: list[BoardView], T_color_board: list[Matrix]) -> dict[str, Matrix]:
    """``T_tool0_color`` from each OpenCV method (methods that fail are left out)."""
    R_g = [v.T_base_tool0[:3, :3] for v in views]
    t_g = [v.T_base_tool0[:3, 3].reshape(3, 1) for v in views]
    R_t = [T[:3, :3] for T in T_color_board]
    t_t = [T[:3, 3].reshape(3, 1) for T in T_color_board]
    out = {}
    for name, flag in METHODS.items():
        try:
            R, t = cv2.calibrateHandEye(R_g, t_g, R_t, t_t, method=flag)
        except cv2.error:
            continue
        if np.all(np.isfinite(R)) and np.all(np.isfinite(t)):
            U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
            out[name] = make_transform(U @ Vt, np.asarray(t, dtype=np.float64).reshape(3))
    return out


def _depth_frame_sigma(
    X: Matrix, jac: FloatArray, fun: FloatArray, T_color_depth: Matrix
) -> tuple[FloatArray, FloatArray]:
    """1-sigma of the depth frame's translation (m) and rotation (rad) per axis."""
    m, n = jac.shape
    s2 = float(fun @ fun) / max(m - n, 1)
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2
    except np.linalg.LinAlgError:
        return np.full(3, np.inf), np.full(3, np.inf)
    # d(T_tool0_camera) for a perturbation delta of X (in X's frame): T = X exp(delta) C, so
    # the depth frame moves by Ad(C^-1) delta; rotation part R_C^T w, translation
    # R_C^T (w x t_C + v) -- linear in delta, propagated exactly.
    C = T_color_depth
    Rc_t = C[:3, :3].T
    A = np.zeros((6, 6))
    A[:3, :3] = Rc_t
    A[3:, :3] = -Rc_t @ _skew(C[:3, 3])
    A[3:, 3:] = Rc_t
    cov_x = A @ cov[:6, :6] @ A.T
    # Express the depth frame's perturbation in tool0 axes (what the user reads).
    R = (X @ C)[:3, :3]
    rot = R @ cov_x[:3, :3] @ R.T
    trans = R @ cov_x[3:, 3:] @ R.T
    return np.sqrt(np.diag(trans)), np.sqrt(np.diag(rot))


def _skew(v: FloatArray) -> FloatArray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def calibrate_hand_eye(
    views: list[BoardView],
    target: CharucoTarget,
    camera: CameraModel,
    *,
    bootstrap: int = 30,
    seed: int = 0,
    progress: ProgressCallback = no_progress,
) -> HandEyeResult:
    """Estimate ``T_tool0_camera`` from board views (see the module docstring).

    Parameters
    ----------
    views : list of BoardView
        Views in which the board was found.
    target : CharucoTarget
        The board.
    camera : CameraModel
        Recorded colour intrinsics and depth-to-colour extrinsic.
    bootstrap : int
        Resamples for the bootstrap uncertainty (0: skip it).
    seed : int
        Seeds the bootstrap.
    progress : callable, optional
        ``progress(done, total)`` over the bootstrap.

    Raises
    ------
    ProcessingError
        Fewer than ``MIN_VIEWS`` usable views, or every closed-form method failed.

    """
    K = camera.color.K
    usable: list[BoardView] = []
    pnp: list[Matrix] = []
    pnp_rms: list[float] = []
    dropped: list[str] = []
    for v in views:
        T, rms = board_pose(v.detection, target, K)
        if rms > MAX_VIEW_RMS_PX:
            dropped.append(f"view {v.index} ({v.label}): PnP residual {rms:.2f} px (misdetection?)")
            continue
        usable.append(v)
        pnp.append(T)
        pnp_rms.append(rms)
    if len(usable) < MIN_VIEWS:
        raise ProcessingError(
            f"the board was usable in only {len(usable)} views (need at least {MIN_VIEWS}); "
            "record the calibration again with the whole board in view from 10-20 poses "
            "rotated about different axes, well lit and in focus"
        )
    closed = _closed_forms(usable, pnp)
    if not closed:
        raise ProcessingError(
            "every cv2.calibrateHandEye method failed: the calibration poses are degenerate "
            "(rotations about one axis only?); record poses that rotate about different axes"
        )
    problem = _Problem(usable, target, K)
    scores: dict[str, tuple[float, Matrix]] = {}
    for name, X in closed.items():
        B = _mean_pose([v.T_base_tool0 @ X @ T for v, T in zip(usable, pnp, strict=True)])
        r = problem.residuals(X, B).reshape(-1, 2)
        scores[name] = (float(np.sqrt(np.mean(np.sum(r * r, axis=1)))), B)
    initial = min(scores, key=lambda n: scores[n][0])
    X, B, fun, jac = problem.refine(closed[initial], scores[initial][1])
    T_color_depth = camera.depth_to_color.T_color_depth
    T_tool0_camera = X @ T_color_depth
    sig_t, sig_r = _depth_frame_sigma(X, jac, fun, T_color_depth)

    boot_t, boot_r = [], []
    rng = np.random.default_rng([seed, 66])
    for b in range(bootstrap):
        subset = sorted(int(i) for i in rng.integers(0, len(usable), len(usable)))
        if len(set(subset)) < 3:
            continue
        Xb, _, _, _ = problem.refine(X, B, subset)
        D = invert(T_tool0_camera) @ (Xb @ T_color_depth)
        boot_t.append(float(np.linalg.norm(D[:3, 3])))
        boot_r.append(rotation_angle(D[:3, :3]))
        progress(b + 1, bootstrap)

    per_view = []
    start = 0
    res = problem.residuals(X, B).reshape(-1, 2)
    for v, rms in zip(usable, pnp_rms, strict=True):
        n = len(v.detection.ids)
        r = res[start : start + n]
        start += n
        per_view.append(
            ViewResidual(
                index=v.index,
                label=v.label,
                corners=n,
                pnp_rms_px=rms,
                refined_rms_px=float(np.sqrt(np.mean(np.sum(r * r, axis=1)))),
            )
        )
    methods = []
    for name, Xm in closed.items():
        D = invert(T_tool0_camera) @ (Xm @ T_color_depth)
        methods.append(
            MethodResult(
                name=name,
                T_tool0_camera=Xm @ T_color_depth,
                reprojection_rms_px=scores[name][0],
                translation_from_final_mm=float(np.linalg.norm(D[:3, 3]) * 1000.0),
                rotation_from_final_deg=math.degrees(rotation_angle(D[:3, :3])),
            )
        )
    return HandEyeResult(
        T_tool0_camera=T_tool0_camera,
        T_tool0_color=X,
        T_base_board=B,
        rms_px=float(np.sqrt(np.mean(np.sum(res * res, axis=1)))),
        sigma_translation_mm=sig_t * 1000.0,
        sigma_rotation_deg=np.degrees(sig_r),
        bootstrap_translation_mm=float(np.sqrt(np.mean(np.square(boot_t))) * 1000.0)
        if boot_t
        else float("nan"),
        bootstrap_rotation_deg=math.degrees(float(np.sqrt(np.mean(np.square(boot_r)))))
        if boot_r
        else float("nan"),
        methods=tuple(methods),
        initial_method=initial,
        views=tuple(per_view),
        dropped=tuple(dropped),
        bootstrap_samples=len(boot_t),
    )


def rotvec_deg(T: Matrix) -> FloatArray:
    """Rotation vector of ``T`` in degrees (for printing)."""
    return np.degrees(matrix_to_rotvec(T[:3, :3]))
