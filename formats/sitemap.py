"""The anatomical map as data, and the one geometric definition of where its sites are on a body.

Shared by the simulator's ground truth (true landmarks, true mesh) and by ``processing``
(detected landmarks, reconstructed surface), which is why it lives in ``formats``: both must
place a site identically, or evaluation would measure the difference between two definitions.
``docs/anatomical-map.md`` states the definition with a figure; in short:

1. **Body frame from the three landmarks in 3-D** (:func:`body_frame_from_landmarks`): origin at
   the nipple midpoint; ``up`` = normalised (midpoint - navel), the midline; ``across`` = right
   nipple -> left nipple, made orthogonal to ``up``; ``anterior`` = across x up, which points out
   of the chest when left and right are labelled correctly.
2. **Planar position** (:func:`planar_site_points`): ``origin + up_mm * up + across_mm * across``
   (converted to metres), straight-line distances in the frontal plane, not arc lengths.
3. **Projection** (:func:`project_sites`): the site is the first point of the body surface hit by
   a ray cast from in front of the body (the planar point moved ``standoff_m`` along
   ``anterior``) along ``-anterior``, with the surface normal there, oriented outwards.

Steps 1-2 are pure numpy; step 3 takes a ray-cast callable (:data:`RayCaster`) so that any
surface representation can serve.

Map files are TOML (``formats/maps/default.toml`` is the built-in one; the format is described
there and in the docs). :func:`load_site_map` validates a user's file and names the file, the site
and the key of anything wrong.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Final, TypeAlias

import numpy as np
import numpy.typing as npt

from formats.config import parse_toml, refuse_unknown_keys
from formats.errors import AuscultError
from formats.geometry import Matrix, Vector, make_transform

SITE_MAP_FORMAT_VERSION: Final = 1
"""Version of the map file format this module reads (``format_version`` in the file)."""

MAPS_DIR: Final = Path(__file__).resolve().parent / "maps"
DEFAULT_MAP: Final = "default"

MIN_NIPPLE_DISTANCE_M: Final = 0.05
MIN_MIDLINE_LENGTH_M: Final = 0.05
MIN_MIDLINE_ANGLE_DEG: Final = 45.0
"""Landmarks closer than these, or a nipple line within this angle of the midline, cannot
define a body frame: such "landmarks" are detection errors, not anatomy."""

_NAME = re.compile(r"^[a-z][a-z0-9_]{0,39}$")
_MAX_UP_MM: Final = 400.0
_MAX_ACROSS_MM: Final = 300.0
_MAX_TOLERANCE_MM: Final = 100.0

FloatArray: TypeAlias = npt.NDArray[np.float64]

RayCaster: TypeAlias = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]
"""``cast(origins (N, 3), directions (N, 3)) -> (t (N,), normals (N, 3))``: distance along each
(unit) direction to the first surface hit (``inf`` for a miss) and the surface normal there
(any sign; NaN for a miss). Open3D's ``RaycastingScene.cast_rays`` provides both."""


class SiteMapError(AuscultError):
    """An anatomical map file is malformed, or landmarks cannot define a body frame."""


@dataclass(frozen=True, kw_only=True)
class Site:
    """One auscultation site of the map.

    Attributes
    ----------
    name : str
        Identifier (lower case, digits, underscores), e.g. ``"mitral"``.
    groups : tuple of str
        Groups it belongs to, e.g. ``("cardiac", "valve", "paper")``.
    up_mm : float
        Offset along the midline from the nipple line, towards the head positive.
    across_mm : float
        Offset across the midline, towards the patient's left positive.
    tolerance_mm : float
        How far the true site may lie from this estimate by anatomy alone (about one ICS).
    reference : str
        The clinical description of the site.
    source : str
        Where the numbers come from (citations and decisions).
    note : str
        Anything else worth knowing.

    """

    name: str
    groups: tuple[str, ...]
    up_mm: float
    across_mm: float
    tolerance_mm: float
    reference: str
    source: str
    note: str = ""

    def as_dict(self) -> dict[str, object]:
        """JSON-ready description."""
        return {
            "name": self.name,
            "groups": list(self.groups),
            "up_mm": self.up_mm,
            "across_mm": self.across_mm,
            "tolerance_mm": self.tolerance_mm,
            "reference": self.reference,
            "source": self.source,
            "note": self.note,
        }


@dataclass(frozen=True, kw_only=True)
class SiteMap:
    """A validated anatomical map: named sites with offsets, tolerances and sources."""

    name: str
    revision: int
    description: str
    sites: tuple[Site, ...]
    origin: str = "<memory>"
    """Where the map was read from (a path or ``builtin:<name>``)."""

    @property
    def names(self) -> tuple[str, ...]:
        """Site names in file order."""
        return tuple(s.name for s in self.sites)

    @property
    def groups(self) -> tuple[str, ...]:
        """Every group used, in first-use order."""
        seen: dict[str, None] = {}
        for s in self.sites:
            for g in s.groups:
                seen.setdefault(g, None)
        return tuple(seen)

    def site(self, name: str) -> Site:
        """The site called ``name``; raises :class:`SiteMapError` listing the known names."""
        for s in self.sites:
            if s.name == name:
                return s
        raise SiteMapError(f"map {self.name!r} has no site {name!r}; it has {list(self.names)}")

    def select(
        self, names: Iterable[str] | None = None, groups: Iterable[str] | None = None
    ) -> SiteMap:
        """The sub-map of the named sites and of every site in one of ``groups``.

        With neither argument, the whole map. Unknown names or groups are an error (a typo
        must not silently drop a site). File order is kept.
        """
        if names is None and groups is None:
            return self
        wanted = set(names or ())
        for n in wanted:
            self.site(n)
        gs = set(groups or ())
        unknown = gs - set(self.groups)
        if unknown:
            raise SiteMapError(
                f"map {self.name!r} has no group {sorted(unknown)}; it has {list(self.groups)}"
            )
        chosen = tuple(s for s in self.sites if s.name in wanted or gs & set(s.groups))
        return SiteMap(
            name=self.name,
            revision=self.revision,
            description=self.description,
            sites=chosen,
            origin=self.origin,
        )

    def as_dict(self) -> dict[str, object]:
        """JSON-ready description (e.g. to record the map used with a result)."""
        return {
            "name": self.name,
            "revision": self.revision,
            "origin": self.origin,
            "sites": [s.as_dict() for s in self.sites],
        }


# --- Reading map files ------------------------------------------------------------------------

_TOP_KEYS: Final = {"format_version", "map", "site"}
_MAP_KEYS: Final = {"name", "revision", "description"}
_SITE_REQUIRED: Final = (
    "name",
    "groups",
    "up_mm",
    "across_mm",
    "tolerance_mm",
    "reference",
    "source",
)
_SITE_KEYS: Final = {*_SITE_REQUIRED, "note"}


def _number(value: object, where: str, key: str, limit: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SiteMapError(f"{where}: {key} must be a number of millimetres, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or abs(v) > limit:
        raise SiteMapError(
            f"{where}: {key} = {value!r} is outside -{limit:g}..{limit:g} mm; offsets are "
            "millimetres from the nipple line and the midline"
        )
    return v


def _text(value: object, where: str, key: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise SiteMapError(f"{where}: {key} must be a non-empty string, got {value!r}")
    return value.strip()


def _parse_site(raw: object, where: str) -> Site:
    if not isinstance(raw, dict):
        raise SiteMapError(f"{where}: each [[site]] must be a table, got {raw!r}")
    name = raw.get("name")
    if isinstance(name, str):
        where = f"{where} ({name!r})"
    refuse_unknown_keys(raw, _SITE_KEYS, where=where, error=SiteMapError)
    missing = [k for k in _SITE_REQUIRED if k not in raw]
    if missing:
        raise SiteMapError(f"{where}: missing key(s) {missing}")
    if not isinstance(name, str) or not _NAME.match(name):
        raise SiteMapError(
            f"{where}: name {name!r} must be lower case letters, digits and underscores "
            "(starting with a letter, at most 40 characters)"
        )
    groups = raw["groups"]
    if (
        not isinstance(groups, list)
        or not groups
        or not all(isinstance(g, str) and _NAME.match(g) for g in groups)
    ):
        raise SiteMapError(
            f'{where}: groups must be a non-empty list of names like "cardiac", got {groups!r}'
        )
    tolerance = _number(raw["tolerance_mm"], where, "tolerance_mm", _MAX_TOLERANCE_MM)
    if tolerance <= 0:
        raise SiteMapError(f"{where}: tolerance_mm must be positive, got {tolerance:g}")
    note = raw.get("note", "")
    if not isinstance(note, str):
        raise SiteMapError(f"{where}: note must be a string, got {note!r}")
    return Site(
        name=name,
        groups=tuple(dict.fromkeys(groups)),
        up_mm=_number(raw["up_mm"], where, "up_mm", _MAX_UP_MM),
        across_mm=_number(raw["across_mm"], where, "across_mm", _MAX_ACROSS_MM),
        tolerance_mm=tolerance,
        reference=_text(raw["reference"], where, "reference"),
        source=_text(raw["source"], where, "source"),
        note=note.strip(),
    )


def _check_version(doc: dict[str, object], origin: str) -> None:
    version = doc.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise SiteMapError(
            f"{origin}: format_version must be an integer (this reader understands "
            f"{SITE_MAP_FORMAT_VERSION}), got {version!r}"
        )
    if version > SITE_MAP_FORMAT_VERSION:
        raise SiteMapError(
            f"{origin} has map format_version {version}, newer than this auscult understands "
            f"({SITE_MAP_FORMAT_VERSION}); upgrade auscult to read it"
        )
    if version < 1:
        raise SiteMapError(f"{origin}: format_version must be >= 1, got {version}")


def _parse_header(doc: dict[str, object], origin: str) -> tuple[str, int, str]:
    """``(name, revision, description)`` from the ``[map]`` table."""
    meta = doc.get("map", {})
    if not isinstance(meta, dict):
        raise SiteMapError(f"{origin}: [map] must be a table")
    refuse_unknown_keys(meta, _MAP_KEYS, where=f"{origin} [map]", error=SiteMapError)
    name = meta.get("name", Path(origin).stem)
    if not isinstance(name, str) or not name.strip():
        raise SiteMapError(f"{origin}: [map] name must be a non-empty string, got {name!r}")
    revision = meta.get("revision", 1)
    if isinstance(revision, bool) or not isinstance(revision, int) or revision < 1:
        raise SiteMapError(f"{origin}: [map] revision must be a positive integer, got {revision!r}")
    description = meta.get("description", "")
    if not isinstance(description, str):
        raise SiteMapError(f"{origin}: [map] description must be a string")
    return name.strip(), revision, description.strip()


def parse_site_map(text: str, *, origin: str = "<string>") -> SiteMap:
    """Parse and validate the TOML text of a map file (see ``formats/maps/default.toml``)."""
    doc = parse_toml(text, origin=origin, error=SiteMapError)
    refuse_unknown_keys(doc, _TOP_KEYS, where=origin, error=SiteMapError)
    _check_version(doc, origin)
    name, revision, description = _parse_header(doc, origin)
    raw_sites = doc.get("site")
    if not isinstance(raw_sites, list) or not raw_sites:
        raise SiteMapError(f"{origin}: the map has no [[site]] entries; add at least one site")
    sites = tuple(_parse_site(raw, f"{origin}: site {i + 1}") for i, raw in enumerate(raw_sites))
    seen: set[str] = set()
    for s in sites:
        if s.name in seen:
            raise SiteMapError(f"{origin}: site name {s.name!r} appears more than once")
        seen.add(s.name)
    return SiteMap(
        name=name, revision=revision, description=description, sites=sites, origin=origin
    )


def load_site_map(path: str | Path) -> SiteMap:
    """Read and validate a map file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise SiteMapError(
            f"map file {p} does not exist; give a TOML map file or one of the built-in maps "
            f"{builtin_map_names()}"
        ) from err
    except (OSError, UnicodeDecodeError) as err:
        raise SiteMapError(f"cannot read map file {p}: {err}") from err
    return parse_site_map(text, origin=str(p))


def builtin_map_names() -> list[str]:
    """Names of the maps shipped in ``formats/maps/``."""
    return sorted(p.stem for p in MAPS_DIR.glob("*.toml"))


def builtin_site_map(name: str = DEFAULT_MAP) -> SiteMap:
    """A map shipped with auscult (``"default"``: valves, Erb's point, anterior lung sites)."""
    path = MAPS_DIR / f"{name}.toml"
    if not path.is_file():
        raise SiteMapError(f"no built-in map {name!r}; built-in maps: {builtin_map_names()}")
    return parse_site_map(path.read_text(encoding="utf-8"), origin=f"builtin:{name}")


def resolve_site_map(spec: str | Path | None = None) -> SiteMap:
    """A map from a command-line value: a built-in name, a file path, or ``None`` (default)."""
    if spec is None:
        return builtin_site_map()
    if isinstance(spec, str) and spec in builtin_map_names():
        return builtin_site_map(spec)
    return load_site_map(spec)


# --- The shared geometric definition ----------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class BodyFrame:
    """The landmark body frame: origin and unit axes, all shape (3,), in the landmarks' frame.

    ``across`` (patient's left), ``up`` (towards the head, along the midline) and ``anterior``
    (out of the chest) form a right-handed orthonormal basis, like ``Frames.BODY``.
    """

    origin: Vector
    across: Vector
    up: Vector
    anterior: Vector

    @property
    def matrix(self) -> Matrix:
        """4x4 pose of this frame in the landmarks' frame (columns across, up, anterior)."""
        return make_transform(np.column_stack([self.across, self.up, self.anterior]), self.origin)

    def planar_point(self, up_mm: float, across_mm: float) -> Vector:
        """The frontal-plane point at offsets (mm) from the nipple midpoint, shape (3,)."""
        out: Vector = self.origin + 1e-3 * (up_mm * self.up + across_mm * self.across)
        return out

    def offsets_mm(self, points: npt.ArrayLike) -> FloatArray:
        """``(up_mm, across_mm, anterior_mm)`` of points (N, 3) in this frame, shape (N, 3)."""
        P = np.asarray(points, dtype=np.float64).reshape(-1, 3) - self.origin
        return 1e3 * np.stack([P @ self.up, P @ self.across, P @ self.anterior], axis=1)


def _point(value: npt.ArrayLike, name: str) -> Vector:
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise SiteMapError(f"landmark {name} must be three finite coordinates, got {value!r}")
    return v


def body_frame_from_landmarks(
    nipple_left: npt.ArrayLike,
    nipple_right: npt.ArrayLike,
    navel: npt.ArrayLike,
    *,
    outward: npt.ArrayLike | None = None,
) -> BodyFrame:
    """The body frame of three landmarks (metres, any common frame).

    Parameters
    ----------
    nipple_left, nipple_right, navel : array_like, shape (3,)
        The patient's left and right nipple and the navel.
    outward : array_like, shape (3,), optional
        A direction known to point out of the chest (e.g. towards the camera, or ``base`` +z
        for a supine patient). If given, an ``anterior`` axis pointing against it means left and
        right were swapped, which is reported instead of silently producing a mirrored frame.

    Raises
    ------
    SiteMapError
        If the landmarks are degenerate (too close, or the nipple line runs along the midline)
        or, with ``outward``, left and right appear swapped.

    """
    L = _point(nipple_left, "nipple_left")
    R = _point(nipple_right, "nipple_right")
    N = _point(navel, "navel")
    mid = 0.5 * (L + R)
    if float(np.linalg.norm(L - R)) < MIN_NIPPLE_DISTANCE_M:
        raise SiteMapError(
            f"the nipples are {np.linalg.norm(L - R) * 1000:.1f} mm apart (< "
            f"{MIN_NIPPLE_DISTANCE_M * 1000:g} mm): they cannot define the body's left-right "
            "axis; check the landmark detections"
        )
    midline = mid - N
    length = float(np.linalg.norm(midline))
    if length < MIN_MIDLINE_LENGTH_M:
        raise SiteMapError(
            f"the navel is {length * 1000:.1f} mm from the nipple midpoint (< "
            f"{MIN_MIDLINE_LENGTH_M * 1000:g} mm): it cannot define the midline; check the "
            "landmark detections"
        )
    up = midline / length
    lr = L - R
    angle = math.degrees(math.acos(min(1.0, abs(float(lr @ up)) / float(np.linalg.norm(lr)))))
    if angle < MIN_MIDLINE_ANGLE_DEG:
        raise SiteMapError(
            f"the nipple line is {angle:.1f} deg from the midline (< {MIN_MIDLINE_ANGLE_DEG:g} "
            "deg); the landmarks do not form a chest; check the detections"
        )
    across = lr - float(lr @ up) * up
    across /= float(np.linalg.norm(across))
    anterior = np.cross(across, up)
    if outward is not None:
        o = np.asarray(outward, dtype=np.float64).reshape(3)
        if float(anterior @ o) < 0.0:
            raise SiteMapError(
                "the body frame's anterior axis points into the body: the left and right "
                "nipple appear swapped (left must be the patient's left); fix the labels"
            )
    return BodyFrame(origin=mid, across=across, up=up, anterior=anterior)


def planar_site_points(frame: BodyFrame, sites: Iterable[Site]) -> FloatArray:
    """Planar positions (N, 3) of ``sites`` in ``frame`` (step 2 of the definition)."""
    rows = [frame.planar_point(s.up_mm, s.across_mm) for s in sites]
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)


@dataclass(frozen=True, kw_only=True)
class SurfaceSite:
    """One site located on a surface.

    Attributes
    ----------
    site : Site
        The map entry.
    planar : ndarray, shape (3,)
        Its planar position in the frontal plane.
    position : ndarray, shape (3,)
        The surface point (NaN if the ray missed the surface).
    normal : ndarray, shape (3,)
        Outward unit surface normal there (NaN if missed).
    hit : bool
        Whether the surface was found in front of the planar point.

    """

    site: Site
    planar: Vector
    position: Vector
    normal: Vector
    hit: bool


DEFAULT_STANDOFF_M: Final = 0.5
"""How far in front of the frontal plane the rays start: outside any adult chest (depths are
well under 0.4 m), so the first hit is the front of the body."""


def project_sites(
    frame: BodyFrame,
    sites: Iterable[Site],
    raycast: RayCaster,
    *,
    standoff_m: float = DEFAULT_STANDOFF_M,
) -> tuple[SurfaceSite, ...]:
    """Step 3: the surface points in front of the sites' planar positions, with normals."""
    chosen = tuple(sites)
    planar = planar_site_points(frame, chosen)
    if not chosen:
        return ()
    origins = planar + standoff_m * frame.anterior
    directions = np.tile(-frame.anterior, (len(chosen), 1))
    t, normals = raycast(origins, directions)
    t = np.asarray(t, dtype=np.float64).reshape(len(chosen))
    normals = np.asarray(normals, dtype=np.float64).reshape(len(chosen), 3)
    out = []
    for i, s in enumerate(chosen):
        hit = bool(np.isfinite(t[i]))
        if hit:
            n = normals[i] / float(np.linalg.norm(normals[i]))
            if float(n @ frame.anterior) < 0.0:
                n = -n  # orient outwards, whatever the surface's own convention
            pos = origins[i] + t[i] * directions[i]
        else:
            n = np.full(3, np.nan)
            pos = np.full(3, np.nan)
        out.append(SurfaceSite(site=s, planar=planar[i], position=pos, normal=n, hit=hit))
    return tuple(out)


def locate_sites(
    nipple_left: npt.ArrayLike,
    nipple_right: npt.ArrayLike,
    navel: npt.ArrayLike,
    sites: Iterable[Site],
    raycast: RayCaster,
    *,
    outward: npt.ArrayLike | None = None,
    standoff_m: float = DEFAULT_STANDOFF_M,
) -> tuple[BodyFrame, tuple[SurfaceSite, ...]]:
    """Steps 1-3 in one call: the body frame and the sites on the surface."""
    frame = body_frame_from_landmarks(nipple_left, nipple_right, navel, outward=outward)
    return frame, project_sites(frame, sites, raycast, standoff_m=standoff_m)
