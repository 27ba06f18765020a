"""A simulated session's ground truth in the terms of ``processing``'s evaluation.

The simulator knows the truth (poses, sites, landmarks, the breathing field, the true surface);
:mod:`processing.session_evaluation` only knows its own :class:`SessionTruth`. This is the one
translation, used by ``auscult evaluate`` and the registration benchmark.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from formats.sitemap import BodyFrame
from processing.evaluation import Truth
from processing.session_evaluation import LandingTruth, SessionTruth
from simulator.ground_truth.files import load_true_surface
from simulator.ground_truth.model import GroundTruthError

if TYPE_CHECKING:
    from pathlib import Path

    from formats.geometry import Matrix
    from simulator.ground_truth.model import GroundTruth


def true_camera_poses(gt: GroundTruth) -> dict[int, Matrix]:
    """Pose index -> where the camera truly was (the ``session`` facts' per-pose truth).

    The arm's kinematic error puts the flange off the pose its controller reports, so the true
    camera is not ``T_base_tool0 @ T_tool0_camera``; the generator recorded where it was.
    """
    poses = (gt.session or {}).get("poses", [])
    out: dict[int, Matrix] = {}
    for pose in poses if isinstance(poses, list) else []:
        try:
            out[int(pose["index"])] = np.asarray(pose["T_base_camera"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as err:
            raise GroundTruthError(
                f"the ground truth's session poses are malformed ({err}); regenerate the session"
            ) from err
    return out


def registration_truth(gt: GroundTruth, directory: Path) -> Truth:
    """What registration is measured against; the true surface is read from ``directory``."""
    vertices, triangles = None, None
    if gt.surface is not None:
        try:
            vertices, triangles = load_true_surface(gt, directory)
        except GroundTruthError as err:
            raise GroundTruthError(f"{err}; cloud-to-surface distances need it") from err
    field = gt.breathing_field() if gt.breathing is not None else None
    return Truth(
        T_tool0_camera=gt.T_tool0_camera,
        camera_poses=true_camera_poses(gt),
        targets={s.name: s.position for s in gt.sites},
        target_normals={s.name: s.normal for s in gt.sites},
        surface_vertices=vertices,
        surface_triangles=triangles,
        displacement=None if field is None else field.displacement,
    )


def session_truth(gt: GroundTruth, directory: Path) -> SessionTruth:
    """Everything ``auscult evaluate`` compares a processed session with."""
    frame = gt.body_frame
    return SessionTruth(
        registration=registration_truth(gt, directory),
        landing=LandingTruth(
            sites={s.name: (s.position, s.normal) for s in gt.sites},
            landmarks={
                "nipple_left": gt.landmarks.nipple_left,
                "nipple_right": gt.landmarks.nipple_right,
                "navel": gt.landmarks.navel,
            },
            frame=BodyFrame(
                origin=frame.origin, across=frame.across, up=frame.up, anterior=frame.anterior
            ),
            acoustic_sites={a.name: (a.position, a.normal) for a in gt.acoustic_sites} or None,
        ),
    )
