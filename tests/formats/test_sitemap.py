"""The anatomical map: built-in file, user files with clear errors, and the shared definition."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from formats import geometry as g
from formats import sitemap as sm

if TYPE_CHECKING:
    from pathlib import Path

# Frame construction is a handful of float64 operations on metre-sized values.
TOL = 1e-12

# Anatomy.md's table: the paper's four valves (up from the nipple line, across from the midline).
PAPER_VALVES = {
    "aortic": (39.0, -13.0),
    "pulmonary": (39.0, 13.0),
    "tricuspid": (-20.6, 13.0),
    "mitral": (-20.6, 100.0),
}

# A supine chest in an arbitrary frame: nipples 210 mm apart, navel 235 mm below (ANSUR men).
LEFT = np.array([0.105, 0.0, 0.25])
RIGHT = np.array([-0.105, 0.0, 0.25])
NAVEL = np.array([0.0, -0.235, 0.24])


def test_builtin_map_has_the_papers_valves_erbs_point_and_anterior_lung_sites() -> None:
    m = sm.builtin_site_map()
    for name, (up, across) in PAPER_VALVES.items():
        s = m.site(name)
        assert (s.up_mm, s.across_mm) == (up, across)
        assert "valve" in s.groups
        assert s.tolerance_mm == pytest.approx(20.0)  # about one intercostal space
        assert s.source
        assert s.reference
    erb = m.site("erb")
    assert erb.across_mm == 13.0  # left sternal border
    assert 0.0 < erb.up_mm < 39.0  # 3rd ICS: between the nipple's 4th and the 2nd
    lung = m.select(groups=["lung_anterior"])
    assert len(lung.sites) == 6
    # Side-to-side comparison: every lung site has its mirror image.
    for s in lung.sites:
        mirror = s.name.replace("left", "@").replace("right", "left").replace("@", "right")
        assert m.site(mirror).across_mm == -s.across_mm
        assert m.site(mirror).up_mm == s.up_mm


def test_selection_by_name_and_group_keeps_file_order() -> None:
    m = sm.builtin_site_map()
    assert m.select(groups=["paper"]).names == ("aortic", "pulmonary", "tricuspid", "mitral")
    both = m.select(names=["erb"], groups=["paper"])
    assert both.names == ("aortic", "pulmonary", "tricuspid", "mitral", "erb")
    assert m.select().names == m.names
    with pytest.raises(sm.SiteMapError, match=r"no site 'erbs'.*'erb'"):
        m.select(names=["erbs"])
    with pytest.raises(sm.SiteMapError, match=r"no group \['valves'\]"):
        m.select(groups=["valves"])


def test_resolve_accepts_a_builtin_name_a_path_or_nothing(tmp_path: Path) -> None:
    assert sm.resolve_site_map(None).name == "default"
    assert sm.resolve_site_map("default").origin == "builtin:default"
    p = tmp_path / "mine.toml"
    p.write_text(_map_text(), encoding="utf-8")
    assert sm.resolve_site_map(p).names == ("apex",)
    assert "default" in sm.builtin_map_names()


def _map_text(site: str | None = None, header: str = "format_version = 1\n") -> str:
    body = site or (
        'name = "apex"\ngroups = ["cardiac"]\nup_mm = -25.0\nacross_mm = 90.0\n'
        'tolerance_mm = 15.0\nreference = "5th ICS MCL"\nsource = "my clinic"\n'
    )
    return f'{header}[map]\nname = "mine"\n\n[[site]]\n{body}'


def test_a_user_map_file_loads(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text(_map_text(), encoding="utf-8")
    m = sm.load_site_map(p)
    assert m.name == "mine"
    s = m.site("apex")
    assert (s.up_mm, s.across_mm, s.tolerance_mm) == (-25.0, 90.0, 15.0)
    assert m.origin == str(p)


GOOD = {
    "name": '"apex"',
    "groups": '["cardiac"]',
    "up_mm": "-25.0",
    "across_mm": "90.0",
    "tolerance_mm": "15.0",
    "reference": '"5th ICS MCL"',
    "source": '"my clinic"',
}


def _site(**changes: str | None) -> str:
    fields = {**GOOD, **changes}
    return "".join(f"{k} = {v}\n" for k, v in fields.items() if v is not None)


@pytest.mark.parametrize(
    ("site", "message"),
    [
        (_site(up_mm=None), r"site 1 \('apex'\): missing key\(s\) \['up_mm'\]"),
        (_site(acros_mm="3.0"), r"unknown key\(s\) \['acros_mm'\]; allowed: \[.*'across_mm'"),
        (_site(up_mm='"39"'), r"up_mm must be a number of millimetres, got '39'"),
        (_site(across_mm="true"), r"across_mm must be a number"),
        (_site(up_mm="4000.0"), r"up_mm = 4000.0 is outside -400..400 mm"),
        (_site(tolerance_mm="0.0"), r"tolerance_mm must be positive"),
        (_site(name='"Mitral valve"'), r"name 'Mitral valve' must be lower case"),
        (_site(groups="[]"), r"groups must be a non-empty list"),
        (_site(source='""'), r"source must be a non-empty string"),
    ],
)
def test_bad_sites_are_reported_with_file_site_and_key(
    tmp_path: Path, site: str, message: str
) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(_map_text(site), encoding="utf-8")
    with pytest.raises(sm.SiteMapError, match=message) as err:
        sm.load_site_map(p)
    assert str(p) in str(err.value)


def test_bad_files_are_reported(tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text("format_version = 1\n[[site]\nname = 1\n", encoding="utf-8")
    with pytest.raises(sm.SiteMapError, match=r"not valid TOML.*line 2"):
        sm.load_site_map(p)
    p.write_text(_map_text(header="format_version = 2\n"), encoding="utf-8")
    with pytest.raises(sm.SiteMapError, match=r"format_version 2, newer.*upgrade auscult"):
        sm.load_site_map(p)
    p.write_text(_map_text(header=""), encoding="utf-8")
    with pytest.raises(sm.SiteMapError, match=r"format_version must be an integer"):
        sm.load_site_map(p)
    p.write_text('format_version = 1\n[map]\nname = "x"\n', encoding="utf-8")
    with pytest.raises(sm.SiteMapError, match=r"no \[\[site\]\] entries"):
        sm.load_site_map(p)
    p.write_text(_map_text() + "\n[[site]]\n" + _site(), encoding="utf-8")
    with pytest.raises(sm.SiteMapError, match=r"'apex' appears more than once"):
        sm.load_site_map(p)
    p.write_text("format_version = 1\nsites = []\n", encoding="utf-8")
    with pytest.raises(
        sm.SiteMapError, match=r"has unknown key\(s\) \['sites'\]; allowed: \[.*'site'"
    ):
        sm.load_site_map(p)
    with pytest.raises(sm.SiteMapError, match=r"does not exist.*built-in maps \['default'"):
        sm.load_site_map(tmp_path / "missing.toml")
    with pytest.raises(sm.SiteMapError, match=r"no built-in map 'paper2'"):
        sm.builtin_site_map("paper2")


def test_body_frame_axes_from_the_landmarks() -> None:
    f = sm.body_frame_from_landmarks(LEFT, RIGHT, NAVEL, outward=[0, 0, 1])
    assert_allclose(f.origin, [0.0, 0.0, 0.25], atol=TOL)
    up = np.array([0.0, 0.235, 0.01]) / math.hypot(0.235, 0.01)
    assert_allclose(f.up, up, atol=TOL)
    # across = right -> left, orthogonalised against up (here already orthogonal)
    assert_allclose(f.across, [1.0, 0.0, 0.0], atol=TOL)
    assert_allclose(f.anterior, np.cross(f.across, f.up), atol=TOL)
    assert f.anterior[2] > 0.99  # out of the (supine) chest
    R = f.matrix[:3, :3]
    assert_allclose(R.T @ R, np.eye(3), atol=TOL)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_across_is_made_orthogonal_to_a_tilted_midline() -> None:
    # Nipples not level with each other: the left one 20 mm higher. The midline still rules.
    left = LEFT + np.array([0.0, 0.02, 0.0])
    f = sm.body_frame_from_landmarks(left, RIGHT, NAVEL)
    assert abs(float(f.across @ f.up)) < TOL
    assert float(f.across @ (left - RIGHT)) > 0


@settings(max_examples=50, deadline=None)
@given(
    rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    shift=st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
)
def test_the_definition_is_independent_of_the_frame_landmarks_are_given_in(
    rotvec: list[float], shift: list[float]
) -> None:
    T = g.make_transform(g.rotvec_to_matrix(rotvec), shift)
    L, R, N = g.transform_points(T, np.stack([LEFT, RIGHT, NAVEL]))
    f0 = sm.body_frame_from_landmarks(LEFT, RIGHT, NAVEL)
    f1 = sm.body_frame_from_landmarks(L, R, N)
    # Rotating and shifting the landmarks moves the frame rigidly with them (1e-9: a few
    # float64 operations on values up to a few metres).
    assert_allclose(f1.matrix, T @ f0.matrix, atol=1e-9)
    sites = sm.builtin_site_map().sites
    assert_allclose(
        sm.planar_site_points(f1, sites),
        g.transform_points(T, sm.planar_site_points(f0, sites)),
        atol=1e-9,
    )


def test_planar_points_are_straight_offsets_in_the_frontal_plane() -> None:
    f = sm.body_frame_from_landmarks(LEFT, RIGHT, NAVEL)
    m = sm.builtin_site_map()
    planar = sm.planar_site_points(f, m.sites)
    offsets = f.offsets_mm(planar)
    expected = np.array([[s.up_mm, s.across_mm, 0.0] for s in m.sites])
    assert_allclose(offsets, expected, atol=1e-9)


def test_swapped_or_degenerate_landmarks_are_refused() -> None:
    with pytest.raises(sm.SiteMapError, match=r"nipple appear swapped"):
        sm.body_frame_from_landmarks(RIGHT, LEFT, NAVEL, outward=[0, 0, 1])
    with pytest.raises(sm.SiteMapError, match=r"nipples are 10.0 mm apart"):
        sm.body_frame_from_landmarks([0.005, 0, 0.25], [-0.005, 0, 0.25], NAVEL)
    with pytest.raises(sm.SiteMapError, match=r"navel is 10.0 mm from the nipple midpoint"):
        sm.body_frame_from_landmarks(LEFT, RIGHT, [0.0, -0.01, 0.25])
    with pytest.raises(sm.SiteMapError, match=r"nipple line is 0.0 deg from the midline"):
        sm.body_frame_from_landmarks([0, 0.1, 0.25], [0, -0.1, 0.25], [0, -0.3, 0.25])
    with pytest.raises(sm.SiteMapError, match=r"landmark navel must be three finite"):
        sm.body_frame_from_landmarks(LEFT, RIGHT, [0.0, np.nan, 0.2])


def _cylinder_caster(radius: float, axis_z: float, inward_normals: bool = False) -> sm.RayCaster:
    """Rays against the upper half of a cylinder along y: x^2 + (z - axis_z)^2 = radius^2."""

    def cast(o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ox, oz = o[:, 0], o[:, 2] - axis_z
        dx, dz = d[:, 0], d[:, 2]
        a = dx**2 + dz**2
        b = 2 * (ox * dx + oz * dz)
        c = ox**2 + oz**2 - radius**2
        disc = b**2 - 4 * a * c
        t = np.where(disc >= 0, (-b - np.sqrt(np.clip(disc, 0, None))) / (2 * a), np.inf)
        hit = np.isfinite(t)
        p = o + np.where(hit, t, 0.0)[:, None] * d
        n = np.stack([p[:, 0], np.zeros(len(p)), p[:, 2] - axis_z], axis=1) / radius
        n[~hit] = np.nan
        return t, (-n if inward_normals else n)

    return cast


def test_sites_are_the_surface_points_in_front_of_the_planar_positions() -> None:
    # A chest as a cylinder of radius 150 mm whose top passes through the nipples.
    radius = 0.15
    left, right = np.array([0.105, 0.0, 0.2]), np.array([-0.105, 0.0, 0.2])
    axis_z = 0.2 - math.sqrt(radius**2 - 0.105**2)
    navel = np.array([0.0, -0.235, 0.2])
    caster = _cylinder_caster(radius, axis_z, inward_normals=True)
    frame, sites = sm.locate_sites(
        left, right, navel, sm.builtin_site_map().sites, caster, outward=[0, 0, 1]
    )
    for s in sites:
        assert s.hit
        x, y = 1e-3 * s.site.across_mm, 1e-3 * s.site.up_mm
        # Straight offsets: the site keeps the planar x and y exactly, whatever the curvature.
        expected = [x, y, axis_z + math.sqrt(radius**2 - x**2)]
        assert_allclose(s.position, expected, atol=1e-12)
        # The normal is the cylinder's, turned outwards although the caster gave inward ones.
        assert_allclose(s.normal, [x, 0.0, expected[2] - axis_z] / np.float64(radius), atol=1e-12)
        assert_allclose(s.planar, frame.planar_point(s.site.up_mm, s.site.across_mm))
    mitral = next(s for s in sites if s.site.name == "mitral")
    arc = radius * math.asin(0.1 / radius)  # what an arc-length offset of 100 mm would differ by
    assert 1000 * (arc - 0.1) > 5.0
    assert frame.offsets_mm(mitral.position)[0, 1] == pytest.approx(100.0, abs=1e-9)


def test_a_ray_that_misses_the_surface_is_reported_not_invented() -> None:
    caster = _cylinder_caster(0.05, 0.15)  # a body narrower than the mitral offset
    _, sites = sm.locate_sites(LEFT, RIGHT, NAVEL, sm.builtin_site_map().sites, caster)
    by_name = {s.site.name: s for s in sites}
    assert by_name["aortic"].hit
    assert not by_name["mitral"].hit
    assert np.all(np.isnan(by_name["mitral"].position))
    assert np.all(np.isnan(by_name["mitral"].normal))
