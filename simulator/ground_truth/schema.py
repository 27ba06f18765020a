"""The ground-truth JSON document: conversion to and from :class:`GroundTruth`, with validation.

The schema is documented in ``docs/ground-truth.md`` and named and versioned by
:data:`formats.documents.GROUND_TRUTH`: readers refuse a newer major version, and a newer
minor version only adds optional keys.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from formats.documents import GROUND_TRUTH
from formats.geometry import Matrix, check_transform
from formats.sitemap import BodyFrame
from formats.topics import Frames
from simulator.anatomy import AcousticSite
from simulator.bodies.body import LANDMARK_NAMES, Landmarks
from simulator.bodies.breathing import BreathingAnchors, BreathingParams
from simulator.errors import SimulationError
from simulator.ground_truth.model import GroundTruth, GroundTruthError, SurfaceRef, TrueSite

FloatArray = npt.NDArray[np.float64]

"""(major, minor). Readers refuse a newer major; a newer minor only adds optional keys."""


def _vec(v: FloatArray) -> list[float]:
    return [float(c) for c in np.asarray(v).reshape(-1)]


def _mat(T: Matrix) -> list[list[float]]:
    return [[float(c) for c in row] for row in np.asarray(T)]


def ground_truth_to_dict(gt: GroundTruth) -> dict[str, object]:
    """The JSON document of ``gt`` (``docs/ground-truth.md``)."""
    frame = gt.body_frame
    return {
        **GROUND_TRUTH.header(),
        "frame": Frames.BASE,
        "units": "m",
        "body": gt.body,
        "placement": gt.placement,
        "T_base_body": _mat(gt.T_base_body),
        "T_base_chest": _mat(gt.T_base_chest),
        "landmarks": {
            n: {
                "position": _vec(getattr(gt.landmarks, n)),
                "normal": _vec(getattr(gt.landmark_normals, n)),
                "position_body": _vec(getattr(gt.landmarks_body, n)),
            }
            for n in ("nipple_left", "nipple_right", "navel")
        },
        "body_frame": {
            "origin": _vec(frame.origin),
            "across": _vec(frame.across),
            "up": _vec(frame.up),
            "anterior": _vec(frame.anterior),
        },
        "site_map": gt.site_map,
        "sites": [
            {
                "name": s.name,
                "groups": list(s.groups),
                "up_mm": s.up_mm,
                "across_mm": s.across_mm,
                "tolerance_mm": s.tolerance_mm,
                "position": _vec(s.position),
                "normal": _vec(s.normal),
                "position_body": _vec(s.position_body),
                "normal_body": _vec(s.normal_body),
                "planar": _vec(s.planar),
            }
            for s in gt.sites
        ],
        "breathing": None if gt.breathing is None else gt.breathing.as_dict(),
        "breathing_anchors": gt.breathing_anchors.as_dict(),
        "surface": None
        if gt.surface is None
        else {
            "file": gt.surface.file,
            "sha256": gt.surface.sha256,
            "frame": gt.surface.frame,
            "vertices": gt.surface.vertices,
            "triangles": gt.surface.triangles,
        },
        "T_tool0_camera": None if gt.T_tool0_camera is None else _mat(gt.T_tool0_camera),
        "session": gt.session,
        "sites_missed": list(gt.sites_missed),
        "acoustic_sites": [
            {
                "name": a.name,
                "position": _vec(a.position),
                "normal": _vec(a.normal),
                "area_radius_mm": a.area_radius_mm,
                "position_body": _vec(a.position_body),
                "normal_body": _vec(a.normal_body),
                "ics": a.ics,
                "chest_wall_mm": a.chest_wall_mm,
                "source_depth_mm": a.source_depth_mm,
            }
            for a in gt.acoustic_sites
        ],
        "anatomy": gt.anatomy,
    }


class _Reader:
    """Typed access to a parsed ground-truth document with errors that name the key."""

    def __init__(self, doc: object, origin: str) -> None:
        if not isinstance(doc, dict):
            raise GroundTruthError(f"{origin}: expected a JSON object at the top level")
        self.doc: dict[str, object] = doc
        self.origin = origin

    def get(self, obj: dict[str, object], key: str, where: str) -> object:
        if key not in obj:
            raise GroundTruthError(f"{self.origin}: {where} lacks the key {key!r}")
        return obj[key]

    def table(self, obj: dict[str, object], key: str, where: str) -> dict[str, object]:
        value = self.get(obj, key, where)
        if not isinstance(value, dict):
            raise GroundTruthError(f"{self.origin}: {where}.{key} must be an object")
        return value

    def array(
        self, obj: dict[str, object], key: str, where: str, shape: tuple[int, ...]
    ) -> FloatArray:
        value = self.get(obj, key, where)
        try:
            a = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise GroundTruthError(f"{self.origin}: {where}.{key} is not numeric: {err}") from err
        if a.shape != shape or not np.all(np.isfinite(a)):
            raise GroundTruthError(
                f"{self.origin}: {where}.{key} must be finite numbers of shape {shape}, "
                f"got shape {a.shape}"
            )
        return a

    def transform(self, obj: dict[str, object], key: str, where: str) -> Matrix:
        a = self.array(obj, key, where, (4, 4))
        try:
            return check_transform(a, name=key)
        except Exception as err:
            raise GroundTruthError(f"{self.origin}: {where}.{key}: {err}") from err


def _check_header(d: dict[str, object], origin: str) -> None:
    GROUND_TRUTH.check(d, where=origin, error=GroundTruthError)
    if d.get("frame") != Frames.BASE:
        raise GroundTruthError(f"{origin}: frame must be {Frames.BASE!r}, got {d.get('frame')!r}")


def _landmarks(r: _Reader) -> tuple[Landmarks, Landmarks, Landmarks]:
    """Positions in base, normals in base, positions in the body frame."""
    lms = r.table(r.doc, "landmarks", "document")
    pos, nrm, pbody = {}, {}, {}
    for n in LANDMARK_NAMES:
        entry = r.table(lms, n, "landmarks")
        pos[n] = r.array(entry, "position", f"landmarks.{n}", (3,))
        nrm[n] = r.array(entry, "normal", f"landmarks.{n}", (3,))
        pbody[n] = r.array(entry, "position_body", f"landmarks.{n}", (3,))
    return Landmarks(**pos), Landmarks(**nrm), Landmarks(**pbody)


def _sites(r: _Reader) -> tuple[TrueSite, ...]:
    raw_sites = r.get(r.doc, "sites", "document")
    if not isinstance(raw_sites, list):
        raise GroundTruthError(f"{r.origin}: sites must be a list")
    sites = []
    for i, raw in enumerate(raw_sites):
        where = f"sites[{i}]"
        if not isinstance(raw, dict):
            raise GroundTruthError(f"{r.origin}: {where} must be an object")
        name = r.get(raw, "name", where)
        groups = r.get(raw, "groups", where)
        if not isinstance(name, str) or not isinstance(groups, list):
            raise GroundTruthError(f"{r.origin}: {where} needs a string name and a list of groups")
        sites.append(
            TrueSite(
                name=name,
                groups=tuple(str(g) for g in groups),
                up_mm=float(r.array(raw, "up_mm", where, ())),
                across_mm=float(r.array(raw, "across_mm", where, ())),
                tolerance_mm=float(r.array(raw, "tolerance_mm", where, ())),
                position=r.array(raw, "position", where, (3,)),
                normal=r.array(raw, "normal", where, (3,)),
                position_body=r.array(raw, "position_body", where, (3,)),
                normal_body=r.array(raw, "normal_body", where, (3,)),
                planar=r.array(raw, "planar", where, (3,)),
            )
        )
    return tuple(sites)


def _entries(r: _Reader, key: str) -> list[tuple[str, dict[str, object]]]:
    """``(where, object)`` of each entry of an optional list (absent: a 1.0 file)."""
    raw = r.doc.get(key, [])
    if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
        raise GroundTruthError(f"{r.origin}: {key} must be a list of objects")
    return [(f"{key}[{i}]", e) for i, e in enumerate(raw)]


def _acoustic_sites(r: _Reader) -> tuple[AcousticSite, ...]:
    out = []
    for where, raw in _entries(r, "acoustic_sites"):
        name, ics = r.get(raw, "name", where), r.get(raw, "ics", where)
        if not isinstance(name, str) or not isinstance(ics, int):
            raise GroundTruthError(f"{r.origin}: {where} needs a string name and an integer ics")
        out.append(
            AcousticSite(
                name=name,
                position=r.array(raw, "position", where, (3,)),
                normal=r.array(raw, "normal", where, (3,)),
                position_body=r.array(raw, "position_body", where, (3,)),
                normal_body=r.array(raw, "normal_body", where, (3,)),
                ics=ics,
                chest_wall_mm=float(r.array(raw, "chest_wall_mm", where, ())),
                source_depth_mm=float(r.array(raw, "source_depth_mm", where, ())),
                area_radius_mm=float(r.array(raw, "area_radius_mm", where, ())),
            )
        )
    return tuple(out)


def _breathing(r: _Reader) -> tuple[BreathingParams | None, BreathingAnchors]:
    raw = r.get(r.doc, "breathing", "document")
    anchors_raw = r.table(r.doc, "breathing_anchors", "document")
    if raw is not None and not isinstance(raw, dict):
        raise GroundTruthError(f"{r.origin}: breathing must be an object or null")
    try:
        params = None if raw is None else BreathingParams.from_dict(raw)
        anchors = BreathingAnchors(**{k: float(v) for k, v in anchors_raw.items()})  # type: ignore[arg-type]
    except (TypeError, ValueError, SimulationError) as err:
        raise GroundTruthError(f"{r.origin}: breathing: {err}") from err
    return params, anchors


def _surface(r: _Reader) -> SurfaceRef | None:
    raw = r.doc.get("surface")
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise GroundTruthError(f"{r.origin}: surface must be an object or null")
    try:
        return SurfaceRef(
            file=str(raw["file"]),
            sha256=str(raw["sha256"]),
            frame=str(raw["frame"]),
            vertices=int(raw["vertices"]),
            triangles=int(raw["triangles"]),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise GroundTruthError(f"{r.origin}: surface: missing or bad {err}") from err


def ground_truth_from_dict(doc: object, *, origin: str = "<dict>") -> GroundTruth:
    """Parse and validate a ground-truth document; errors name the file and the key."""
    r = _Reader(doc, origin)
    d = r.doc
    _check_header(d, origin)
    landmarks, normals, landmarks_body = _landmarks(r)
    bf = r.table(d, "body_frame", "document")
    frame = BodyFrame(
        origin=r.array(bf, "origin", "body_frame", (3,)),
        across=r.array(bf, "across", "body_frame", (3,)),
        up=r.array(bf, "up", "body_frame", (3,)),
        anterior=r.array(bf, "anterior", "body_frame", (3,)),
    )
    breathing, anchors = _breathing(r)
    session = d.get("session")
    if session is not None and not isinstance(session, dict):
        raise GroundTruthError(f"{origin}: session must be an object or null")
    hand_eye = d.get("T_tool0_camera")
    missed = d.get("sites_missed", [])
    anatomy = d.get("anatomy")
    if not isinstance(missed, list) or not all(isinstance(m, str) for m in missed):
        raise GroundTruthError(f"{origin}: sites_missed must be a list of site names")
    if anatomy is not None and not isinstance(anatomy, dict):
        raise GroundTruthError(f"{origin}: anatomy must be an object or null")
    return GroundTruth(
        body=r.table(d, "body", "document"),
        placement=r.table(d, "placement", "document"),
        T_base_body=r.transform(d, "T_base_body", "document"),
        T_base_chest=r.transform(d, "T_base_chest", "document"),
        landmarks=landmarks,
        landmarks_body=landmarks_body,
        landmark_normals=normals,
        body_frame=frame,
        sites=_sites(r),
        site_map=r.table(d, "site_map", "document"),
        breathing=breathing,
        breathing_anchors=anchors,
        surface=_surface(r),
        T_tool0_camera=None if hand_eye is None else r.transform(d, "T_tool0_camera", "document"),
        session=session,
        acoustic_sites=_acoustic_sites(r),
        sites_missed=tuple(missed),
        anatomy=anatomy,
    )
