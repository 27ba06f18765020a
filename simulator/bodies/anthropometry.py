"""Torso dimensions of real adults (ANSUR II), and how a synthetic body draws its own.

The generator needs a handful of measurements that fix a torso's size and proportions: chest
breadth, depth and circumference at nipple level, the waist at the navel, shoulder breadth,
stature and the vertical nipple-to-navel distance. ANSUR II (US Army, 2012; public domain) has
all of them for 4,082 men and 1,986 women. The project ships only their per-sex means and
covariance (``ansur2_torso_stats.json``, computed from the table
``anthropometry/ansur2_torso.csv``; the tests recompute and compare them), so bodies can be
generated without the table; with the table at hand a body can instead copy one real person
(:func:`sample_dimensions` with ``table=``).

ANSUR's ``chestheight`` is the standing height of the chest landmark (taken to be nipple level)
and ``waistheightomphalion`` the height of the navel: their difference is the nipple-to-navel
distance. Inter-nipple distance is not in ANSUR; it is 210 mm in men and 203 mm in women on
average (n = 100 and 54, no SD published) and is scaled here with chest breadth.
"""

from __future__ import annotations

import csv
import functools
import json
import math
from dataclasses import asdict, dataclass, fields
from enum import StrEnum
from importlib import resources
from typing import TYPE_CHECKING, Final

import numpy as np
import numpy.typing as npt

from simulator.bodies.errors import BodyError

if TYPE_CHECKING:
    from pathlib import Path


class Sex(StrEnum):
    """The body's sex, which selects the ANSUR subpopulation and the chest shape."""

    MALE = "male"
    FEMALE = "female"


STATS_RESOURCE: Final = "ansur2_torso_stats.json"
"""Per-sex means and covariances shipped with the package."""

COLUMNS: Final = (
    "stature",
    "biacromial_breadth",
    "chest_breadth",
    "chest_depth",
    "chest_circumference",
    "nipple_to_navel",
    "waist_breadth",
    "waist_depth",
    "waist_circumference",
)
"""The measurements a torso is built from, in :class:`TorsoDimensions` order (mm)."""

_CSV_COLUMNS: Final = {
    "stature": "stature",
    "biacromial_breadth": "biacromialbreadth",
    "chest_breadth": "chestbreadth",
    "chest_depth": "chestdepth",
    "chest_circumference": "chestcircumference",
    "waist_breadth": "waistbreadth",
    "waist_depth": "waistdepth",
    "waist_circumference": "waistcircumference",
}
_CSV_SEX: Final = {Sex.MALE: "Male", Sex.FEMALE: "Female"}

INTER_NIPPLE_MEAN_MM: Final = {Sex.MALE: 210.0, Sex.FEMALE: 203.0}
"""Mean inter-nipple distance (anatomy.md: n = 100 men, n = 54 women)."""
CHEST_BREADTH_MEAN_MM: Final = {Sex.MALE: 289.4, Sex.FEMALE: 269.3}
"""ANSUR II means, the reference for scaling the inter-nipple distance with chest breadth."""

MAX_MAHALANOBIS_SQ: Final = 16.92
"""Multivariate draws are redrawn while their squared Mahalanobis distance from the mean exceeds
the chi-square(9) 95 % quantile: the tails of a fitted normal (and jointly odd combinations,
such as a tall person with a tiny waist) are not people, and the shape model is tuned for the
central part of the population."""

# Plausibility limits (mm) for dimensions supplied by a caller: far outside any adult.
_LIMITS_MM: Final = {
    "stature": (1200.0, 2200.0),
    "biacromial_breadth": (250.0, 550.0),
    "chest_breadth": (180.0, 420.0),
    "chest_depth": (150.0, 400.0),
    "chest_circumference": (650.0, 1500.0),
    "nipple_to_navel": (90.0, 380.0),
    "waist_breadth": (180.0, 500.0),
    "waist_depth": (120.0, 450.0),
    "waist_circumference": (550.0, 1500.0),
    "inter_nipple": (140.0, 280.0),
}


@dataclass(frozen=True, kw_only=True)
class TorsoDimensions:
    """The measurements a generated torso reproduces, in millimetres.

    Chest breadth, depth and circumference are taken at nipple level (ANSUR: bust point level for
    women, so depth includes the breasts); waist breadth, depth and circumference at the navel
    (omphalion). ``nipple_to_navel`` is vertical (along the body's long axis).
    """

    stature: float
    biacromial_breadth: float
    chest_breadth: float
    chest_depth: float
    chest_circumference: float
    nipple_to_navel: float
    waist_breadth: float
    waist_depth: float
    waist_circumference: float
    inter_nipple: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            lo, hi = _LIMITS_MM[f.name]
            if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
                raise BodyError(
                    f"torso dimension {f.name} = {value!r} mm is outside the plausible adult "
                    f"range {lo:g}..{hi:g} mm; check the units (millimetres) or the source row"
                )
        if self.inter_nipple >= self.chest_breadth:
            raise BodyError(
                f"inter-nipple distance {self.inter_nipple:g} mm must be smaller than the chest "
                f"breadth {self.chest_breadth:g} mm"
            )

    def as_dict(self) -> dict[str, float]:
        """The dimensions as a plain mapping (for JSON)."""
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, float]) -> TorsoDimensions:
        """Inverse of :meth:`as_dict`; raises :class:`BodyError` naming a missing key."""
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in data]
        if missing:
            raise BodyError(f"torso dimensions lack {missing}; expected keys {names}")
        return cls(**{n: float(data[n]) for n in names})


@dataclass(frozen=True, kw_only=True)
class SexStatistics:
    """Mean (shape (9,)) and covariance (9, 9) of :data:`COLUMNS` for one sex, in mm."""

    n: int
    mean: npt.NDArray[np.float64]
    cov: npt.NDArray[np.float64]

    @property
    def std(self) -> npt.NDArray[np.float64]:
        """Standard deviations, shape (9,)."""
        return np.sqrt(np.diag(self.cov))


def _read_table(path: Path, sex: Sex) -> npt.NDArray[np.float64]:
    """Rows of :data:`COLUMNS` for one sex, shape (N, 9)."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as err:
        raise BodyError(f"cannot read the ANSUR table {path}: {err}") from err
    out = []
    for i, row in enumerate(rows):
        if row.get("Gender") != _CSV_SEX[sex]:
            continue
        try:
            values = {k: float(row[c]) for k, c in _CSV_COLUMNS.items()}
            values["nipple_to_navel"] = float(row["chestheight"]) - float(
                row["waistheightomphalion"]
            )
        except (KeyError, TypeError, ValueError) as err:
            raise BodyError(
                f"{path} row {i + 2} is not an ANSUR torso row ({err!r}); expected the columns "
                f"{sorted({*_CSV_COLUMNS.values(), 'chestheight', 'waistheightomphalion'})}"
            ) from err
        out.append([values[c] for c in COLUMNS])
    if not out:
        raise BodyError(f"{path} has no rows with Gender = {_CSV_SEX[sex]!r}")
    return np.asarray(out, dtype=np.float64)


@functools.cache
def shipped_statistics() -> dict[Sex, SexStatistics]:
    """The per-sex statistics shipped with the package (no external data needed; read once)."""
    text = resources.files("simulator.bodies").joinpath(STATS_RESOURCE).read_text("utf-8")
    doc = json.loads(text)
    if list(doc["columns"]) != list(COLUMNS):
        raise BodyError(f"{STATS_RESOURCE} has columns {doc['columns']}, expected {COLUMNS}")
    return {
        Sex(name): SexStatistics(
            n=int(s["n"]),
            mean=np.asarray(s["mean"], dtype=np.float64),
            cov=np.asarray(s["cov"], dtype=np.float64),
        )
        for name, s in doc["sexes"].items()
    }


def mean_dimensions(sex: Sex | str) -> TorsoDimensions:
    """The average adult of ``sex`` (ANSUR II means)."""
    s = Sex(sex)
    return _dimensions(shipped_statistics()[s].mean, s, rng=None)


def sample_dimensions(sex: Sex | str, seed: int, *, table: Path | None = None) -> TorsoDimensions:
    """Dimensions of one synthetic adult of ``sex``, reproducible from ``seed``.

    Parameters
    ----------
    sex : Sex or str
        ``"male"`` or ``"female"``.
    seed : int
        Seed of the draw (and of the inter-nipple jitter).
    table : Path, optional
        The ANSUR II torso CSV. If given, one real person of that sex is copied (a uniformly
        drawn row); otherwise the measurements come from the multivariate normal fitted to the
        table (shipped statistics), redrawn until the draw lies within the central 95 % of
        that distribution (:data:`MAX_MAHALANOBIS_SQ`).

    """
    s = Sex(sex)
    rng = np.random.default_rng(seed)
    if table is not None:
        rows = _read_table(table, s)
        return _dimensions(rows[int(rng.integers(rows.shape[0]))], s, rng=rng)
    stats = shipped_statistics()[s]
    inv_cov = np.linalg.inv(stats.cov)
    for _ in range(1000):
        draw = rng.multivariate_normal(stats.mean, stats.cov)
        d = draw - stats.mean
        if float(d @ inv_cov @ d) <= MAX_MAHALANOBIS_SQ:
            return _dimensions(draw, s, rng=rng)
    raise BodyError(f"could not draw plausible dimensions for seed {seed}")  # pragma: no cover


def _dimensions(
    values: npt.NDArray[np.float64], sex: Sex, *, rng: np.random.Generator | None
) -> TorsoDimensions:
    d = dict(zip(COLUMNS, (float(v) for v in values), strict=True))
    # Inter-nipple distance scales with chest breadth; people differ by a few mm beyond that.
    jitter = 0.0 if rng is None else float(rng.normal(0.0, 5.0))
    scale = d["chest_breadth"] / CHEST_BREADTH_MEAN_MM[sex]
    inter = INTER_NIPPLE_MEAN_MM[sex] * scale + jitter
    return TorsoDimensions(**d, inter_nipple=inter)
