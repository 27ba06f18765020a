"""Safe speeds for the scan's joint moves, and the abortable move itself.

The scan moves with ``moveJ`` (a synchronised trapezoid in joint space, the shortest and most
predictable motion between IK solutions on one branch). Its *joint* speed is the rig config's
``ur.joint_speed_rad_s``, but near a patient the limit that matters is the *Cartesian* speed of
the tool: ``safety.max_linear_speed_m_s``. For a joint move ``q(s) = q0 + s (q1 - q0)`` the
leading joint moves at ``v`` when ``ds/dt = v / |q1 - q0|_inf``, so a point ``p`` of the tool
moves at ``|dp/ds| v / |q1 - q0|_inf``. :func:`safe_joint_speed` samples ``|dp/ds|`` along the
path for the flange, the camera and the stethoscope tip (forward kinematics at 65 points, 5 %
margin for the sampling) and lowers ``v`` until the fastest of them stays at the limit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Final

import numpy as np

from formats.geometry import transform_points
from rig.kinematics import fk

if TYPE_CHECKING:
    import threading

    import numpy.typing as npt

    from rig.ur.driver import MotionResult, UrRobot

_SAMPLES: Final = 65
_MARGIN: Final = 1.05
MIN_JOINT_SPEED_RAD_S: Final = 0.01


def safe_joint_speed(
    q_from: npt.ArrayLike,
    q_to: npt.ArrayLike,
    *,
    joint_speed_rad_s: float,
    max_tool_speed_m_s: float,
    points_in_tool0: npt.ArrayLike,
) -> float:
    """The leading-joint speed keeping every point of the tool at or below the speed limit.

    Parameters
    ----------
    q_from, q_to : array_like (6,)
        Start and target joints, rad.
    joint_speed_rad_s : float
        The speed wanted (an upper bound on the result).
    max_tool_speed_m_s : float
        Cartesian limit for every point.
    points_in_tool0 : array_like (N, 3)
        Points of the tool, in ``tool0`` (the flange origin is always included).

    """
    q0 = np.asarray(q_from, dtype=np.float64)
    q1 = np.asarray(q_to, dtype=np.float64)
    delta = q1 - q0
    lead = float(np.abs(delta).max())
    if lead < 1e-9:
        return joint_speed_rad_s
    points = np.vstack([np.zeros((1, 3)), np.asarray(points_in_tool0, dtype=np.float64)])
    s = np.linspace(0.0, 1.0, _SAMPLES)
    path = np.stack([transform_points(fk(q0 + si * delta), points) for si in s])  # (S, N, 3)
    dp_ds = np.linalg.norm(np.diff(path, axis=0), axis=2) / (s[1] - s[0])
    peak = float(dp_ds.max()) * _MARGIN
    if peak <= 0:
        return joint_speed_rad_s
    allowed = max_tool_speed_m_s * lead / peak
    return float(max(MIN_JOINT_SPEED_RAD_S, min(joint_speed_rad_s, allowed)))


def move_joints(
    robot: UrRobot,
    q: npt.ArrayLike,
    *,
    speed_rad_s: float,
    acceleration_rad_s2: float,
    abort: threading.Event,
) -> MotionResult:
    """Start an asynchronous moveJ and wait for it; ``abort`` stops the robot (any thread)."""
    handle = robot.move_j(q, speed=speed_rad_s, acceleration=acceleration_rad_s2)
    return robot.wait(handle, abort=abort)
