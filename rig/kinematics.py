"""UR5e forward and inverse kinematics from Universal Robots' published DH table.

Why our own: the recorder, the virtual camera and the simulated controller all need the flange
pose for a joint vector (and back) without a robot to ask, and every part must agree to well
below a millimetre. The solver is the closed form for UR's geometry (three parallel middle axes,
a spherical-offset wrist): up to 8 solutions, one per choice of shoulder (left/right), wrist
(flip/no flip) and elbow (up/down).

Conventions
-----------
* ``q`` is a float64 array of shape (6,), radians, in UR's joint order (``formats.topics.
  JOINT_NAMES``). DH offsets are zero, so ``q`` is exactly what the controller reports.
* ``fk(q)`` returns ``T_base_tool0`` (4x4): the pose of the flange frame ``tool0`` in the
  controller's ``base`` frame, i.e. what ``getActualTCPPose()`` reports with a zero TCP offset.
* ``ik(T)`` returns every solution wrapped to (-pi, pi]; ``ik_nearest(T, q_ref)`` picks the
  branch nearest ``q_ref`` and shifts each joint by multiples of 2 pi to be nearest ``q_ref``
  within the joint limits (UR5e joints turn +-360 deg, so two turns' worth of choices exist).

A real controller uses per-unit calibrated kinematics that differ from this nominal table by
fractions of a millimetre; session files record the measured TCP pose as well as the joints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from formats.geometry import Matrix, Vector, check_transform, invert
from rig.errors import JointLimitError, KinematicsError, SingularityError, UnreachablePoseError

if TYPE_CHECKING:
    from collections.abc import Sequence

TWO_PI = 2.0 * math.pi
_RESIDUAL_TOL_M = 1e-7
"""Every returned solution is re-checked with FK; the closed form is exact to ~1e-12 m, so a
residual above this means a numeric failure (e.g. at a boundary), and the candidate is dropped."""
_CLIP_TOL = 1e-9
"""Arguments of acos/asin this far outside [-1, 1] are rounding at a boundary, not unreachable."""


@dataclass(frozen=True, kw_only=True)
class DhParameters:
    """Standard (distal) Denavit-Hartenberg table of a 6-axis UR arm; metres and radians."""

    a: tuple[float, float, float, float, float, float]
    d: tuple[float, float, float, float, float, float]
    alpha: tuple[float, float, float, float, float, float]


UR5E_DH = DhParameters(
    a=(0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
    d=(0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
    alpha=(math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0),
)
"""UR's published UR5e table. a3 is -0.3922 (the UR5's -0.39225 is wrong for the e-Series)."""


@dataclass(frozen=True, kw_only=True)
class JointLimits:
    """Position and speed limits per joint.

    Attributes
    ----------
    lower, upper : ndarray, shape (6,)
        Position limits in radians (UR5e: -2 pi .. 2 pi on every joint).
    max_speed : ndarray, shape (6,)
        Speed limits in rad/s (UR5e: pi, i.e. 180 deg/s, on every joint).

    """

    lower: Vector = field(default_factory=lambda: np.full(6, -TWO_PI))
    upper: Vector = field(default_factory=lambda: np.full(6, TWO_PI))
    max_speed: Vector = field(default_factory=lambda: np.full(6, math.pi))

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "max_speed"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (6,) or not np.all(np.isfinite(value)):
                raise KinematicsError(f"joint limit {name} must be 6 finite numbers, got {value}")
            object.__setattr__(self, name, value)
        if np.any(self.lower >= self.upper):
            raise KinematicsError(
                f"joint limits need lower < upper per joint, got {self.lower} / {self.upper}"
            )
        if np.any(self.max_speed <= 0):
            raise KinematicsError(f"joint speed limits must be positive, got {self.max_speed}")

    def contains(self, q: npt.ArrayLike) -> bool:
        """Whether every joint of ``q`` lies within its position limits."""
        v = np.asarray(q, dtype=np.float64)
        return bool(np.all(v >= self.lower) and np.all(v <= self.upper))


UR5E_LIMITS = JointLimits()


@dataclass(frozen=True, kw_only=True)
class SingularityMargins:
    """How far from each UR singularity an IK solution must stay to be accepted.

    Attributes
    ----------
    wrist_sin : float
        Minimum ``|sin q5|``: at 0 joints 4 and 6 line up and the wrist loses a degree of freedom.
    elbow_sin : float
        Minimum ``|sin q3|``: at 0 the arm is stretched (or folded) and cannot move radially.
    shoulder_m : float
        Minimum distance in metres between the wrist centre's horizontal distance from the base
        axis and ``d4``: there the two shoulder solutions merge and joint 1 speeds blow up.

    """

    wrist_sin: float = 0.05
    elbow_sin: float = 0.05
    shoulder_m: float = 0.02


@dataclass(frozen=True, kw_only=True)
class SingularityDistances:
    """How far a joint vector is from each singularity (see :class:`SingularityMargins`)."""

    wrist_sin: float
    elbow_sin: float
    shoulder_m: float

    def violations(self, margins: SingularityMargins) -> list[str]:
        """Names of the singularities closer than ``margins`` allow."""
        out = []
        if self.wrist_sin < margins.wrist_sin:
            out.append(f"wrist (|sin q5| = {self.wrist_sin:.3g} < {margins.wrist_sin})")
        if self.elbow_sin < margins.elbow_sin:
            out.append(f"elbow (|sin q3| = {self.elbow_sin:.3g} < {margins.elbow_sin})")
        if self.shoulder_m < margins.shoulder_m:
            out.append(f"shoulder ({self.shoulder_m * 1e3:.1f} mm < {margins.shoulder_m * 1e3} mm)")
        return out


def dh_transform(theta: float, d: float, a: float, alpha: float) -> Matrix:
    """One DH link: ``Rz(theta) @ Tz(d) @ Tx(a) @ Rx(alpha)`` as a 4x4 matrix."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _dh_inverse(theta: float, d: float, a: float, alpha: float) -> Matrix:
    return invert(dh_transform(theta, d, a, alpha))


def _check_q(q: npt.ArrayLike, name: str = "q") -> Vector:
    v = np.asarray(q, dtype=np.float64)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise KinematicsError(f"{name} must be 6 finite joint angles in radians, got {v!r}")
    return v


def fk_frames(q: npt.ArrayLike, dh: DhParameters = UR5E_DH) -> list[Matrix]:
    """Poses ``T_base_link_i`` of the six DH frames (the last one is ``tool0``).

    Parameters
    ----------
    q : array_like, shape (6,)
        Joint angles in radians.
    dh : DhParameters
        The arm's DH table.

    """
    v = _check_q(q)
    T = np.eye(4)
    frames = []
    for i in range(6):
        T = T @ dh_transform(float(v[i]), dh.d[i], dh.a[i], dh.alpha[i])
        frames.append(T)
    return frames


def fk(q: npt.ArrayLike, dh: DhParameters = UR5E_DH) -> Matrix:
    """``T_base_tool0`` (4x4) for joint angles ``q`` (shape (6,), radians)."""
    return fk_frames(q, dh)[-1]


def wrap_to_pi(q: npt.ArrayLike) -> Vector:
    """Angles wrapped to (-pi, pi]."""
    v = np.asarray(q, dtype=np.float64)
    w = np.mod(v + math.pi, TWO_PI) - math.pi
    return np.where(w <= -math.pi, w + TWO_PI, w)


def wrap_nearest(
    q: npt.ArrayLike, q_ref: npt.ArrayLike, limits: JointLimits = UR5E_LIMITS
) -> Vector | None:
    """``q`` with each joint shifted by a multiple of 2 pi to be nearest ``q_ref`` within limits.

    Returns ``None`` when some joint has no shift that fits its limits.
    """
    v = _check_q(q)
    ref = _check_q(q_ref, "q_ref")
    out = np.empty(6)
    for i in range(6):
        base = float(v[i]) + TWO_PI * round((float(ref[i]) - float(v[i])) / TWO_PI)
        candidates = [base + k * TWO_PI for k in (-1, 0, 1)]
        inside = [c for c in candidates if limits.lower[i] <= c <= limits.upper[i]]
        if not inside:
            return None
        r = float(ref[i])
        out[i] = min(inside, key=lambda c: abs(c - r))
    return out


def singularity_distances(q: npt.ArrayLike, dh: DhParameters = UR5E_DH) -> SingularityDistances:
    """How close ``q`` is to the wrist, elbow and shoulder singularities."""
    v = _check_q(q)
    frames = fk_frames(v, dh)
    wrist_centre = frames[4][:3, 3]
    radial = math.hypot(float(wrist_centre[0]), float(wrist_centre[1]))
    return SingularityDistances(
        wrist_sin=abs(math.sin(float(v[4]))),
        elbow_sin=abs(math.sin(float(v[2]))),
        shoulder_m=abs(radial - abs(dh.d[3])),
    )


def _clipped(x: float) -> float | None:
    if x > 1.0 + _CLIP_TOL or x < -1.0 - _CLIP_TOL:
        return None
    return min(1.0, max(-1.0, x))


IkBranch = int
"""An IK branch, 0..7: ``4 * shoulder + 2 * wrist + elbow`` (each bit one of two choices).
A continuous motion away from singularities stays on one branch, which is how the simulated
controller keeps a moveL on the configuration it started in."""


def ik(
    T_base_tool0: npt.ArrayLike, dh: DhParameters = UR5E_DH, *, q6_if_singular: float = 0.0
) -> list[Vector]:
    """Every joint solution placing ``tool0`` at ``T_base_tool0``, each wrapped to (-pi, pi].

    Parameters
    ----------
    T_base_tool0 : array_like, shape (4, 4)
        Flange pose in the base frame.
    dh : DhParameters
        The arm's DH table (UR geometry: joints 2-4 parallel, a4 = a5 = a6 = 0).
    q6_if_singular : float
        At a wrist singularity (``sin q5 == 0``) only ``q4 + q6`` is determined; ``q6`` takes
        this value (pass the current ``q6`` to stay put) and ``q4`` absorbs the rest.

    Returns
    -------
    list of ndarray, shape (6,)
        Up to 8 distinct solutions, in branch order (see :data:`IkBranch`).

    Raises
    ------
    UnreachablePoseError
        If no solution exists, with the reason (too far, or the wrist centre too close to the
        base axis).

    """
    T = check_transform(T_base_tool0, name="T_base_tool0")
    solutions: list[Vector] = []
    for _, q in _solve(T, dh, q6_if_singular, range(8)):
        if not any(float(np.abs(q - s).max()) < 1e-9 for s in solutions):
            solutions.append(q)
    return solutions


def ik_branch(
    T_base_tool0: npt.ArrayLike,
    branch: IkBranch,
    dh: DhParameters = UR5E_DH,
    *,
    q6_if_singular: float = 0.0,
) -> Vector:
    """The one solution on ``branch`` (see :data:`IkBranch`), wrapped to (-pi, pi].

    About an eighth of the cost of :func:`ik`; the simulated controller calls it every tick of a
    linear move. Raises :class:`UnreachablePoseError` when that branch has no solution.
    """
    if branch not in range(8):
        raise KinematicsError(f"IK branch must be 0..7, got {branch}")
    T = check_transform(T_base_tool0, name="T_base_tool0")
    for _, q in _solve(T, dh, q6_if_singular, (branch,)):
        return q
    raise UnreachablePoseError(
        f"pose at {np.round(T[:3, 3], 4).tolist()} m has no solution on IK branch {branch}; "
        "the motion would have to pass through a singularity or leave the workspace"
    )


def branch_of(q: npt.ArrayLike, dh: DhParameters = UR5E_DH) -> IkBranch:
    """The IK branch that joint vector ``q`` lies on."""
    v = wrap_to_pi(_check_q(q))
    T = fk(v, dh)
    best, best_err = 0, math.inf
    for branch, s in _solve(T, dh, float(v[5]), range(8)):
        err = float(np.abs(wrap_to_pi(s - v)).max())
        if err < best_err:
            best, best_err = branch, err
    return best


def _solve(
    T: Matrix, dh: DhParameters, q6_if_singular: float, branches: Sequence[int] | range
) -> list[tuple[int, Vector]]:
    """Closed-form solutions of the requested branches (raises if the pose is out of reach)."""
    d = dh.d
    p = T[:3, 3]
    wrist = p - d[5] * T[:3, 2]
    radial = math.hypot(float(wrist[0]), float(wrist[1]))
    if radial < abs(d[3]) - _CLIP_TOL:
        raise UnreachablePoseError(
            f"pose at {np.round(p, 4).tolist()} m puts the wrist centre {radial * 1e3:.1f} mm "
            f"from the base axis, inside the {abs(d[3]) * 1e3:.1f} mm the shoulder offset needs; "
            "move the target further from the base axis"
        )
    wanted = set(branches)
    phi = math.atan2(float(wrist[1]), float(wrist[0]))
    psi = math.asin(max(-1.0, min(1.0, d[3] / radial))) if radial > 0 else math.pi / 2
    out: list[tuple[int, Vector]] = []
    reasons: set[str] = set()
    for shoulder, q1 in enumerate((phi + psi, phi + math.pi - psi)):
        if any(b >> 2 == shoulder for b in wanted):
            out.extend(
                _solve_shoulder(
                    T,
                    dh,
                    shoulder=shoulder,
                    q1=q1,
                    q6_if_singular=q6_if_singular,
                    wanted=wanted,
                    reasons=reasons,
                )
            )
    if not out and len(wanted) == 8:
        distance = float(np.linalg.norm(wrist - np.array([0.0, 0.0, d[0]])))
        raise UnreachablePoseError(
            f"pose at {np.round(p, 4).tolist()} m is out of reach: wrist centre "
            f"{distance * 1e3:.0f} mm from the shoulder, the arm reaches about "
            f"{(abs(dh.a[1]) + abs(dh.a[2])) * 1e3:.0f} mm "
            f"({', '.join(sorted(reasons)) or 'no branch'} fails); bring the target closer"
        )
    return out


def _solve_shoulder(
    T: Matrix,
    dh: DhParameters,
    *,
    shoulder: int,
    q1: float,
    q6_if_singular: float,
    wanted: set[int],
    reasons: set[str],
) -> list[tuple[int, Vector]]:
    """Wrist (q5, q6) and arm (q2, q3, q4) for one shoulder angle ``q1``."""
    a, d, alpha = dh.a, dh.d, dh.alpha
    R = T[:3, :3]
    s1, c1 = math.sin(q1), math.cos(q1)
    c5 = _clipped((float(T[0, 3]) * s1 - float(T[1, 3]) * c1 - d[3]) / d[5])
    if c5 is None:
        reasons.add("wrist offset")
        return []
    out = []
    for wrist_bit, wrist_sign in enumerate((1.0, -1.0)):
        if not any(b >> 1 == 2 * shoulder + wrist_bit for b in wanted):
            continue
        q5 = wrist_sign * math.acos(c5)
        s5 = math.sin(q5)
        if abs(s5) < 1e-10:
            q6 = q6_if_singular
        else:
            vx = float(R[0, 0]) * s1 - float(R[1, 0]) * c1
            vy = float(R[0, 1]) * s1 - float(R[1, 1]) * c1
            q6 = math.atan2(-vy / s5, vx / s5)
        T14 = (
            _dh_inverse(q1, d[0], a[0], alpha[0])
            @ T
            @ _dh_inverse(q6, d[5], a[5], alpha[5])
            @ _dh_inverse(q5, d[4], a[4], alpha[4])
        )
        x, y = float(T14[0, 3]), float(T14[1, 3])
        c3 = _clipped((x * x + y * y - a[1] ** 2 - a[2] ** 2) / (2.0 * a[1] * a[2]))
        if c3 is None:
            reasons.add("reach")
            continue
        for elbow_bit, elbow_sign in enumerate((1.0, -1.0)):
            branch = 4 * shoulder + 2 * wrist_bit + elbow_bit
            if branch not in wanted:
                continue
            q3 = elbow_sign * math.acos(c3)
            q2 = math.atan2(y, x) - math.atan2(a[2] * math.sin(q3), a[1] + a[2] * math.cos(q3))
            T13 = dh_transform(q2, d[1], a[1], alpha[1]) @ dh_transform(q3, d[2], a[2], alpha[2])
            T34 = invert(T13) @ T14
            q4 = math.atan2(float(T34[1, 0]), float(T34[0, 0]))
            q = wrap_to_pi(np.array([q1, q2, q3, q4, q5, q6]))
            if float(np.abs(fk(q, dh)[:3, 3] - T[:3, 3]).max()) <= _RESIDUAL_TOL_M:
                out.append((branch, q))
    return out


def ik_nearest(
    T_base_tool0: npt.ArrayLike,
    q_ref: npt.ArrayLike,
    dh: DhParameters = UR5E_DH,
    *,
    limits: JointLimits = UR5E_LIMITS,
    margins: SingularityMargins | None = None,
) -> Vector:
    """The solution for ``T_base_tool0`` nearest ``q_ref`` (Euclidean distance in joint space).

    Each joint is first shifted by multiples of 2 pi to be nearest ``q_ref`` within ``limits``,
    so a wrist that sits at +300 deg stays there instead of unwinding a full turn.

    Parameters
    ----------
    T_base_tool0 : array_like, shape (4, 4)
        Flange pose in the base frame.
    q_ref : array_like, shape (6,)
        Reference joints, e.g. the robot's current ones.
    dh : DhParameters
        The arm's DH table.
    limits : JointLimits
        Position limits the result must respect.
    margins : SingularityMargins, optional
        If given, solutions closer than these to a singularity are rejected.

    Raises
    ------
    UnreachablePoseError
        No solution at all.
    JointLimitError
        Every solution violates the limits.
    SingularityError
        Every solution within the limits is too close to a singularity.

    """
    ref = _check_q(q_ref, "q_ref")
    solutions = ik(T_base_tool0, dh, q6_if_singular=float(wrap_to_pi(ref[5])))
    candidates: list[Vector] = []
    for s in solutions:
        shifted = wrap_nearest(s, ref, limits)
        if shifted is not None:
            candidates.append(shifted)
    if not candidates:
        raise JointLimitError(
            f"all {len(solutions)} IK solutions violate the joint limits "
            f"{limits.lower.tolist()} .. {limits.upper.tolist()}; widen them or change the pose"
        )
    if margins is not None:
        rejected: list[str] = []
        kept = []
        for c in candidates:
            why = singularity_distances(c, dh).violations(margins)
            if why:
                rejected.extend(why)
            else:
                kept.append(c)
        if not kept:
            why_all = "; ".join(sorted(set(rejected)))
            raise SingularityError(
                f"every IK solution is too close to a singularity: {why_all}; "
                "tilt or move the target away from it"
            )
        candidates = kept
    return min(candidates, key=lambda c: float(np.linalg.norm(c - ref)))
