"""A body's rib cage as the stethoscope meets it: intercostal spaces, sternum, clavicle, apex.

The anatomical map (``formats.sitemap``) is the *estimator's* assumption: the nipple on the 4th
intercostal space (ICS), fixed offsets of adult men. A real chest varies around it, so the
simulator draws, per body, the few rib-cage facts that decide where the heart and lungs are
heard, from the published statistics collected in ``../shared/reference/anatomy.md``
("Inter-subject variability"), by sex and scaled with stature, BMI, age and breast volume where
the figures allow. Every number here is listed with its source (or marked *chosen*) in
``docs/anatomy-model.md``.

Heights are **depths below the sternal notch** along the body's long axis (mm, positive towards
the feet); lateral positions are distances from the midline (mm). A *level* is a continuous
ICS coordinate: level ``k`` is the middle of the k-th ICS at the sternal border, ``k + 0.5`` the
(k+1)-th rib. The nipple's level is what anchors this model to a body's skin
(:mod:`simulator.anatomy.sites`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from statistics import NormalDist
from typing import Final

import numpy as np

from simulator.bodies.anthropometry import COLUMNS, Sex, shipped_statistics

# --- published figures (anatomy.md, "Inter-subject variability") -------------------------------

MANUBRIUM_MM: Final = {Sex.MALE: (51.2, 6.0), Sex.FEMALE: (46.7, 5.1)}
"""Manubrium length, notch to 2nd costal notch, mean and SD (CT sternum study, n = 200)."""
STERNAL_BODY_MM: Final = {Sex.MALE: (102.4, 13.3), Sex.FEMALE: (86.6, 9.7)}
"""Sternal body, 2nd to 7th costal notch, mean and SD (same study)."""
CLAVICLE_MM: Final = {Sex.MALE: (166.8, 7.3), Sex.FEMALE: (151.0, 8.2)}
"""Clavicle length, mean and SD (cadaveric, n = 68); the midclavicular line is half of it."""
CHEST_WALL_MM: Final = {Sex.MALE: 42.0, Sex.FEMALE: 49.0}
"""Chest-wall thickness at the 2nd ICS, midclavicular line, by sex (CT; cohort BMI 26 +- 7)."""
CHEST_WALL_SD_MM: Final = 14.0
"""Its SD over both sexes (41 +- 14 mm, Schroeder, Injury 2013)."""
CHEST_WALL_COHORT_BMI: Final = (26.0, 7.0)
"""BMI mean and SD of that cohort."""
NIPPLE_ICS_MALE: Final = {3: 0.01, 4: 0.75, 5: 0.23, 6: 0.01}
"""Nipple-areola centre over the ICS, men (Beer et al. 2001: 4th 75 %, 5th 23 %; the missing
2 % split between the 3rd and 6th: *chosen*)."""
NIPPLE_LOW_SHARE_FEMALE: Final = 0.44
"""Women's sides whose nipple-level line reaches the 6th ICS or lower (Bowness 2015)."""
APEX_LATERAL_RANGE_MM: Final = (70.0, 100.0)
"""Apex from the midline: normal range; beyond 100 mm suggests an enlarged heart (Eilen 1983)."""

# --- chosen parameters (no published figure; why in docs/anatomy-model.md) --------------------

STATURE_CORRELATION: Final = 0.5
"""*Chosen*: correlation of sternum and clavicle lengths with stature."""
PITCH_TAPER: Final = (1.04, 1.02, 1.0, 0.98, 0.96)
"""*Chosen*: relative rib spacing along the sternal body, 2nd-3rd ... 6th-7th costal notch
("closer at the lower sternum"); mean 1, so the mean pitch is body length / 5."""
STERNUM_WIDTH_MM: Final = {Sex.MALE: (26.0, 2.5), Sex.FEMALE: (24.0, 2.5)}
"""*Chosen*: sternum width at the ICS used for auscultation, mean and SD (the map's 25.99 mm for
men has no traced source; women a little narrower)."""
DROP_PER_ICS_MM: Final = 1.5
"""*Chosen*: how much lower an ICS lies at the midclavicular line than at the sternal border,
per space below the 2nd (the lower costal cartilages rise towards the sternum); linear from
the sternal border to the MCL, constant beyond it."""
BMI_POPULATION: Final = (26.0, 4.5)
"""*Chosen*: adult BMI mean and SD (the CT cohort's mean; a general-population spread)."""
BMI_RANGE: Final = (16.0, 50.0)
WAIST_BMI_CORRELATION: Final = 0.8
"""*Chosen*: correlation of BMI with the waist circumference (ANSUR has no weight per torso)."""
CHEST_WALL_BMI_CORRELATION: Final = 0.6
"""*Chosen*: correlation of chest-wall thickness with BMI ("rises with BMI", no r published)."""
CHEST_WALL_MIN_MM: Final = 12.0
AGE_RANGE_Y: Final = (20.0, 75.0)
"""*Chosen*: adults drawn uniformly in this age range (no age is known of a torso)."""
NIPPLE_OFFSET_MALE: Final = 0.35
"""*Chosen*: a man's nipple lies within +-0.35 of a space from the ICS middle (over the space,
not the rib, as the source reports it)."""
FEMALE_NIPPLE_SD: Final = 0.8
"""*Chosen*: SD (in spaces) of a woman's nipple level; the mean follows from
:data:`NIPPLE_LOW_SHARE_FEMALE`."""
FEMALE_NIPPLE_BREAST_R: Final = 0.5
FEMALE_NIPPLE_AGE_R: Final = 0.3
"""*Chosen*: correlations of a woman's nipple level with breast volume and age ("lower with
age and breast volume", qualitative)."""
BREAST_PROJECTION_MM: Final = (32.5, 7.2)
"""Mean and SD of the generated torsos' breast projection (``torso_shape``: uniform 20-45 mm)."""
APEX_LATERAL_MM: Final = (85.0, 7.5)
"""*Chosen*: apex distance from the midline, mean and SD, truncated to the normal range."""
APEX_ICS: Final = {5: 0.7, 6: 0.3}
"""Apex in the 5th or 6th ICS (Zobec Logar 2011); the split is *chosen*."""
TRICUSPID_ICS: Final = {4: 0.5, 5: 0.5}
"""Tricuspid area at the 4th or 5th ICS (sources disagree); equal shares *chosen*."""
AXILLARY_BEYOND_MCL_MM: Final = 30.0
"""~ anterior axillary line lateral of the MCL: the 30 mm band of Zobec Logar 2011."""

_FEMALE_NIPPLE_MEAN: Final = 5.5 - FEMALE_NIPPLE_SD * NormalDist().inv_cdf(
    1.0 - NIPPLE_LOW_SHARE_FEMALE
)
"""Mean level with P(level >= 5.5) = 0.44: about 5.38."""


@dataclass(frozen=True, kw_only=True)
class Thorax:
    """One body's drawn rib cage (millimetres unless named otherwise).

    Attributes
    ----------
    sex : Sex
    age_y, stature_mm, bmi : float
        The covariates used (drawn when the body does not carry them).
    manubrium_mm, sternal_body_mm : float
        Notch to 2nd costal notch; 2nd to 7th costal notch.
    rib_pitch_mm : tuple of float
        Costal-notch spacing 2nd-3rd, ..., 6th-7th along the sternum.
    sternum_width_mm, clavicle_mm : float
    nipple_level : float
        The nipple's ICS level (4.2: over the 4th ICS, a little below its middle).
    apex_lateral_mm : float
        Cardiac apex from the midline.
    apex_ics, tricuspid_ics : int
        ICS of the apex and of the tricuspid area.
    chest_wall_mm : float
        Chest-wall thickness at the 2nd ICS, midclavicular line.

    """

    sex: Sex
    age_y: float
    stature_mm: float
    bmi: float
    manubrium_mm: float
    sternal_body_mm: float
    rib_pitch_mm: tuple[float, ...]
    sternum_width_mm: float
    clavicle_mm: float
    nipple_level: float
    apex_lateral_mm: float
    apex_ics: int
    tricuspid_ics: int
    chest_wall_mm: float

    @property
    def mcl_mm(self) -> float:
        """The midclavicular line's distance from the midline."""
        return self.clavicle_mm / 2.0

    @property
    def nipple_ics(self) -> int:
        """The ICS the nipple lies over."""
        return round(self.nipple_level)

    def depth_mm(self, level: float, lateral_mm: float) -> float:
        """Depth below the sternal notch of an ICS level at a distance from the midline."""
        notches = self.manubrium_mm + np.concatenate([[0.0], np.cumsum(self.rib_pitch_mm)])
        notches = np.append(notches, notches[-1] + self.rib_pitch_mm[-1])  # 8th, extrapolated
        at_sternum = float(np.interp(level, 1.5 + np.arange(notches.size), notches))
        border = self.sternum_width_mm / 2.0
        lateral = max(0.0, abs(lateral_mm) - border) / (self.mcl_mm - border)
        return at_sternum + DROP_PER_ICS_MM * (level - 2.0) * min(lateral, 1.0)

    def ics_sternal_mm(self) -> tuple[float, ...]:
        """Depths of the 2nd to 6th ICS at the sternal border."""
        return tuple(self.depth_mm(k, self.sternum_width_mm / 2.0) for k in range(2, 7))

    def ics_mcl_mm(self) -> tuple[float, ...]:
        """Depths of the 2nd to 6th ICS at the midclavicular line."""
        return tuple(self.depth_mm(k, self.mcl_mm) for k in range(2, 7))

    def as_dict(self) -> dict[str, object]:
        """JSON-ready, with the derived ICS depths."""
        d = asdict(self)
        d["sex"] = self.sex.value
        d["rib_pitch_mm"] = [round(p, 3) for p in self.rib_pitch_mm]
        d["mcl_mm"] = self.mcl_mm
        d["nipple_ics"] = self.nipple_ics
        d["ics_sternal_mm"] = [round(v, 3) for v in self.ics_sternal_mm()]
        d["ics_mcl_mm"] = [round(v, 3) for v in self.ics_mcl_mm()]
        return {k: round(v, 3) if isinstance(v, float) else v for k, v in d.items()}


@dataclass(frozen=True, kw_only=True)
class Covariates:
    """What a body tells the draw; ``None``: unknown, drawn from the population.

    ``waist_circumference_mm`` stands in for BMI (ANSUR torsos carry no weight);
    ``breast_projection_mm`` for breast volume.
    """

    stature_mm: float | None = None
    waist_circumference_mm: float | None = None
    breast_projection_mm: float | None = None
    age_y: float | None = None


def _normal(rng: np.random.Generator, mean_sd: tuple[float, float], z: float, r: float) -> float:
    """A normal draw with the given mean and SD, correlated ``r`` with the standard score ``z``."""
    mean, sd = mean_sd
    return mean + sd * (r * z + math.sqrt(1.0 - r * r) * float(rng.standard_normal()))


def _categorical(rng: np.random.Generator, shares: dict[int, float]) -> int:
    keys = list(shares)
    return int(keys[int(rng.choice(len(keys), p=list(shares.values())))])


def draw_thorax(sex: Sex | str, rng: np.random.Generator, covariates: Covariates) -> Thorax:
    """One body's rib cage, drawn from the published statistics (see the module notes)."""
    s = Sex(sex)
    stats = shipped_statistics()[s]
    i_stature, i_waist = COLUMNS.index("stature"), COLUMNS.index("waist_circumference")
    stature_mean, stature_sd = float(stats.mean[i_stature]), float(stats.std[i_stature])
    stature = covariates.stature_mm
    if stature is None:
        stature = stature_mean + stature_sd * float(rng.standard_normal())
    z_stature = (stature - stature_mean) / stature_sd
    waist = covariates.waist_circumference_mm
    z_waist = (
        float(rng.standard_normal())
        if waist is None
        else (waist - stats.mean[i_waist]) / stats.std[i_waist]
    )
    bmi = float(
        np.clip(_normal(rng, BMI_POPULATION, float(z_waist), WAIST_BMI_CORRELATION), *BMI_RANGE)
    )
    age = covariates.age_y if covariates.age_y is not None else float(rng.uniform(*AGE_RANGE_Y))

    manubrium = _normal(rng, MANUBRIUM_MM[s], z_stature, STATURE_CORRELATION)
    body = _normal(rng, STERNAL_BODY_MM[s], z_stature, STATURE_CORRELATION)
    clavicle = _normal(rng, CLAVICLE_MM[s], z_stature, STATURE_CORRELATION)
    width = _normal(rng, STERNUM_WIDTH_MM[s], 0.0, 0.0)
    pitch = tuple(body / len(PITCH_TAPER) * w for w in PITCH_TAPER)

    if s is Sex.MALE:
        level = _categorical(rng, NIPPLE_ICS_MALE) + float(
            rng.uniform(-NIPPLE_OFFSET_MALE, NIPPLE_OFFSET_MALE)
        )
    else:
        proj = covariates.breast_projection_mm
        mean_b, sd_b = BREAST_PROJECTION_MM
        z_breast = float(rng.standard_normal()) if proj is None else (proj - mean_b) / sd_b
        z_age = (age - sum(AGE_RANGE_Y) / 2) / ((AGE_RANGE_Y[1] - AGE_RANGE_Y[0]) / math.sqrt(12))
        rb, ra = FEMALE_NIPPLE_BREAST_R, FEMALE_NIPPLE_AGE_R
        z = rb * z_breast + ra * z_age + math.sqrt(1 - rb * rb - ra * ra) * rng.standard_normal()
        level = _FEMALE_NIPPLE_MEAN + FEMALE_NIPPLE_SD * float(z)
    bmi_mean, bmi_sd = CHEST_WALL_COHORT_BMI
    r = CHEST_WALL_BMI_CORRELATION
    chest_wall = CHEST_WALL_MM[s] + r * CHEST_WALL_SD_MM * (bmi - bmi_mean) / bmi_sd
    chest_wall += CHEST_WALL_SD_MM * math.sqrt(1 - r * r) * float(rng.standard_normal())
    lo, hi = APEX_LATERAL_RANGE_MM
    apex = lo - 1.0
    while not lo <= apex <= hi:
        apex = _normal(rng, APEX_LATERAL_MM, 0.0, 0.0)
    return Thorax(
        sex=s,
        age_y=age,
        stature_mm=stature,
        bmi=bmi,
        manubrium_mm=manubrium,
        sternal_body_mm=body,
        rib_pitch_mm=pitch,
        sternum_width_mm=width,
        clavicle_mm=clavicle,
        nipple_level=float(np.clip(level, 3.0, 7.0)),
        apex_lateral_mm=apex,
        apex_ics=_categorical(rng, APEX_ICS),
        tricuspid_ics=_categorical(rng, TRICUSPID_ICS),
        chest_wall_mm=max(CHEST_WALL_MIN_MM, chest_wall),
    )
