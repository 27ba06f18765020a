"""What a review shows, read once from a session folder: targets, views, surface, records.

Everything comes from files ``auscult process`` wrote (``processed/``) and from the recording
itself, which is only read:

* the targets under review (``processed/targets.json`` or a revision), parsed with
  :mod:`formats.targets` from the very bytes whose SHA-256 the page and the approval carry;
* ``registration.json`` (each view's registered camera pose) and ``landmarks.json``;
* per registered view, the colour frame the landing stage used (the one nearest the view's
  stamp), as the JPEG the session stores, with the colour intrinsics and ``T_base_color``, so
  that the page can draw on the undecorated image and a dragged pixel can be turned into a ray;
* the merged surface cloud (``surface.ply``) with its colours and normals.

Paths from outside (the ``--targets`` option, an approval's file reference) go through
:func:`inside_session`, which refuses anything that leaves the session folder.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import numpy.typing as npt

from formats.errors import AuscultError
from formats.geometry import check_transform, invert, transform_points
from formats.reader import SessionReader
from formats.session_folder import (
    APPROVAL_FILE,
    PROCESSED_DIR,
    SESSION_FILE,
    TARGETS_FILE,
    SessionFolder,
)
from formats.targets import TargetsDocument, TargetsError, sha256_file, targets_from_dict
from review.errors import ReviewError

if TYPE_CHECKING:
    from formats.camera import CameraIntrinsics
    from formats.geometry import Matrix

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
DEFAULT_TARGETS: Final = f"{PROCESSED_DIR}/{TARGETS_FILE}"
COLOUR_SEARCH_NS: Final = 1_000_000_000
"""The colour frame of a view is searched this far either side of the view's stamp (frames come
at 30 fps; the landing stage took the nearest one inside the pose's capture window)."""


def inside_session(session_dir: Path, relative: str) -> Path:
    """``session_dir / relative``, refusing absolute paths, ``..`` and symlinks leading out."""
    rel = PurePosixPath(relative)
    if rel.is_absolute() or not rel.parts or ".." in rel.parts or "\\" in relative:
        raise ReviewError(
            f"{relative!r} is not a path inside the session folder; name files relative to it "
            "(for example processed/targets.json)"
        )
    path = session_dir.joinpath(*rel.parts)
    root = session_dir.resolve()
    if not path.resolve().is_relative_to(root):
        raise ReviewError(f"{relative!r} leads outside the session folder {session_dir}")
    return path


def default_targets(session_dir: Path) -> str:
    """The targets to review: those the current approval names, else ``processed/targets.json``.

    Re-opening a session that was approved with edits continues from the approved revision
    rather than silently starting again from the processed output.
    """
    try:
        doc = json.loads((session_dir / APPROVAL_FILE).read_bytes())
        path = doc["targets"]["path"]
    except (OSError, ValueError, KeyError, TypeError):
        return DEFAULT_TARGETS
    if not isinstance(path, str):
        return DEFAULT_TARGETS
    try:
        return path if inside_session(session_dir, path).is_file() else DEFAULT_TARGETS
    except ReviewError:
        return DEFAULT_TARGETS


@dataclass(frozen=True, kw_only=True, eq=False)
class ColourView:
    """One scan view as the page shows it.

    Attributes
    ----------
    index : int
        Scan pose index.
    label : str
        The pose's label (``x=-100mm h=300mm``).
    image : bytes
        The colour frame as recorded (JPEG; PNG in sessions that stored PNG).
    intrinsics : CameraIntrinsics
        Colour intrinsics (pixels).
    T_base_color : ndarray, shape (4, 4)
        Registered pose of ``camera_color_optical_frame`` in ``base``.
    overlay : Path or None
        Processing's drawing of this view (``processed/overlay_NN.png``), when it exists.

    """

    index: int
    label: str
    image: bytes
    intrinsics: CameraIntrinsics
    T_base_color: Matrix
    overlay: Path | None

    @property
    def media_type(self) -> str:
        """MIME type of :attr:`image`, from its magic bytes."""
        return "image/png" if self.image.startswith(b"\x89PNG") else "image/jpeg"

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self.intrinsics.width, self.intrinsics.height

    def project(self, points: npt.ArrayLike) -> FloatArray:
        """Pixels (N, 2) of ``base`` points (N, 3); NaN for points behind the camera."""
        P = transform_points(invert(self.T_base_color), np.asarray(points, dtype=np.float64))
        uv = np.full((len(P), 2), np.nan)
        front = P[:, 2] > 1e-3
        if front.any():
            uv[front] = self.intrinsics.project(P[front])
        return uv

    def pixel_scale(self, point: npt.ArrayLike) -> float:
        """Pixels per metre at ``point`` (for drawing radii)."""
        z = float(transform_points(invert(self.T_base_color), np.reshape(point, (1, 3)))[0, 2])
        return self.intrinsics.fx / max(z, 1e-3)

    def ray(self, u: float, v: float) -> tuple[FloatArray, FloatArray]:
        """Origin and unit direction (both (3,), ``base``) of the ray through pixel ``(u, v)``."""
        d_cam = self.intrinsics.deproject([u], [v], [1.0])[0]
        R = self.T_base_color[:3, :3]
        d = R @ d_cam
        return self.T_base_color[:3, 3].copy(), d / float(np.linalg.norm(d))


@dataclass(frozen=True, kw_only=True, eq=False)
class ReviewInputs:
    """Everything a review reads, with the hashes that bind a decision to it.

    Attributes
    ----------
    session_dir : Path
        The session folder.
    session_sha256 : str
        Of ``session.mcap`` when it was read.
    targets_path : str
        The targets under review, POSIX path relative to the session folder.
    targets : TargetsDocument
        Parsed from the bytes hashed in ``targets_sha256``.
    targets_sha256 : str
    registration : dict
        ``registration.json`` as written.
    landmarks : dict or None
        ``landmarks.json``, when present.
    views : tuple of ColourView
    surface_points : ndarray, shape (N, 3)
        The merged cloud, ``base``, metres.
    surface_colours : ndarray, shape (N, 3) or None
        RGB in 0..1.
    surface_normals : ndarray, shape (N, 3) or None
    session_record : dict
        The recording's ``auscult.session`` metadata (id, subject pseudonym, date, operator).

    """

    session_dir: Path
    session_sha256: str
    targets_path: str
    targets: TargetsDocument
    targets_sha256: str
    registration: dict[str, Any]
    landmarks: dict[str, Any] | None
    views: tuple[ColourView, ...]
    surface_points: FloatArray
    surface_colours: FloatArray | None
    surface_normals: FloatArray | None
    session_record: dict[str, str]

    @property
    def session_file(self) -> Path:
        """``session.mcap``."""
        return self.session_dir / SESSION_FILE

    def view(self, index: int) -> ColourView:
        """The view of scan pose ``index``."""
        for v in self.views:
            if v.index == index:
                return v
        raise ReviewError(f"there is no view {index}; views: {[v.index for v in self.views]}")


def read_targets(session_dir: Path, relative: str) -> tuple[TargetsDocument, str]:
    """The targets file ``relative`` and the SHA-256 of exactly the bytes parsed."""
    path = inside_session(session_dir, relative)
    try:
        data = path.read_bytes()
    except FileNotFoundError as err:
        raise ReviewError(
            f"no targets at {path}; run `auscult process {session_dir}` first"
        ) from err
    except OSError as err:
        raise ReviewError(f"cannot read {path}: {err}") from err
    try:
        doc = targets_from_dict(json.loads(data), where=str(path))
    except ValueError as err:
        raise ReviewError(f"{path} is not valid JSON ({err}); process the session again") from err
    except TargetsError as err:
        raise ReviewError(str(err)) from err
    return doc, hashlib.sha256(data).hexdigest()


def _json_file(path: Path, *, required: bool) -> dict[str, Any] | None:
    try:
        doc = json.loads(path.read_bytes())
    except FileNotFoundError as err:
        if required:
            raise ReviewError(f"{path} is missing; run `auscult process` on the session") from err
        return None
    except (OSError, ValueError) as err:
        raise ReviewError(f"cannot read {path} ({err}); process the session again") from err
    if not isinstance(doc, dict):
        raise ReviewError(f"{path} does not hold a JSON object; process the session again")
    return doc


def _views(session_dir: Path, registration: dict[str, Any]) -> tuple[ColourView, ...]:
    """The colour frame of every registered view, with its pose (see the module docstring)."""
    views = []
    try:
        with SessionReader(session_dir / SESSION_FILE) as reader:
            camera = reader.camera_model()
            T_depth_color = invert(camera.depth_to_color.T_color_depth)
            for raw in registration.get("views", []):
                index, stamp = int(raw["index"]), int(raw["stamp_ns"])
                T_base_depth = check_transform(raw["T_base_camera"], name="T_base_camera")
                frames = list(
                    reader.encoded_color(stamp - COLOUR_SEARCH_NS, stamp + COLOUR_SEARCH_NS)
                )
                if not frames:
                    logger.warning("view %d has no colour frame near its stamp; left out", index)
                    continue
                nearest = min(frames, key=lambda f: abs(f.stamp_ns - stamp))
                overlay = (
                    session_dir / PROCESSED_DIR / f"overlay_{index:02d}.png"
                )  # processing.overlays
                views.append(
                    ColourView(
                        index=index,
                        label=str(raw.get("label", "")),
                        image=bytes(nearest.data),
                        intrinsics=camera.color,
                        T_base_color=T_base_depth @ T_depth_color,
                        overlay=overlay if overlay.is_file() else None,
                    )
                )
    except (KeyError, TypeError, ValueError) as err:
        raise ReviewError(
            f"registration.json's views are malformed ({err}); process the session again"
        ) from err
    except AuscultError as err:
        raise ReviewError(f"cannot read the views from {SESSION_FILE}: {err}") from err
    return tuple(views)


def _surface(path: Path) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
    import open3d as o3d  # noqa: PLC0415 - heavy; only needed once per review

    if not path.is_file():
        raise ReviewError(f"no reconstructed surface at {path}; run `auscult process` first")
    cloud = o3d.io.read_point_cloud(path)
    points = np.asarray(cloud.points, dtype=np.float64).copy()
    if len(points) < 100:
        raise ReviewError(f"{path} holds {len(points)} points; process the session again")
    colours = np.asarray(cloud.colors, dtype=np.float64).copy() if cloud.has_colors() else None
    normals = np.asarray(cloud.normals, dtype=np.float64).copy() if cloud.has_normals() else None
    return points, colours, normals


def load_review_inputs(session_dir: Path, targets_path: str | None = None) -> ReviewInputs:
    """Read a processed session for review (see the module docstring).

    Raises
    ------
    ReviewError
        The folder is not a processed session, a file is malformed, or the targets were derived
        from another recording.

    """
    session_dir = Path(session_dir)
    session = session_dir / SESSION_FILE
    if not session.is_file():
        raise ReviewError(f"{session} does not exist; is {session_dir} a session folder?")
    relative = targets_path or default_targets(session_dir)
    targets, targets_sha = read_targets(session_dir, relative)
    session_sha = sha256_file(session)
    if targets.session_sha256 != session_sha:
        raise ReviewError(
            f"{relative} was derived from another recording (SHA-256 "
            f"{targets.session_sha256[:12]}..., {SESSION_FILE} has {session_sha[:12]}...); "
            f"run `auscult process {session_dir}` again"
        )
    folder = SessionFolder(session_dir)
    registration = _json_file(folder.registration, required=True)
    assert registration is not None
    points, colours, normals = _surface(folder.surface)
    try:
        with SessionReader(session) as reader:
            info = reader.session
            record = {
                "session_id": info.session_id,
                "subject_id": info.subject_id,
                "operator": info.operator,
                "created_utc": time.strftime(
                    "%Y-%m-%dT%H:%M:%SZ", time.gmtime(info.created_ns // 1_000_000_000)
                ),
                "kind": str(info.kind),
            }
    except AuscultError as err:
        raise ReviewError(f"cannot read {session}: {err}") from err
    return ReviewInputs(
        session_dir=session_dir,
        session_sha256=session_sha,
        targets_path=relative,
        targets=targets,
        targets_sha256=targets_sha,
        registration=registration,
        landmarks=_json_file(folder.landmarks, required=False),
        views=_views(session_dir, registration),
        surface_points=points,
        surface_colours=colours,
        surface_normals=normals,
        session_record=record,
    )
