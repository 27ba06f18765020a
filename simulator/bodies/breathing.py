"""Quiet breathing as a smooth displacement field of the chest and abdominal wall.

Quiet breathing moves the upper chest wall 3-5 mm forward and upward and 1-2 mm sideways, at
12-20 breaths a minute (``anatomy.md``). The field here is the product of a waveform ``w(t)`` in
[0, 1] (0 at the end of expiration, the rest pose; 1 at the end of inspiration) and a spatial
amplitude ``A(p)`` in the body frame::

    A_z(p) = (a_chest c(y) + a_abdomen b(y)) h(z)      forwards (anterior)
    A_y(p) =  a_up c(y) h(z)                           towards the head (the "pump handle")
    A_x(p) =  a_lateral (c(y) + b(y)) h(z) x / x_ref   outwards on both sides ("bucket handle")

``c`` is a smooth plateau over the upper chest (from just below the nipple line to the armpits),
``b`` a plateau over the abdomen around the navel; both fall smoothly to zero towards the neck
and the hips. ``h`` rises smoothly from 0 at the bed (the back does not move: the bed holds it)
to 1 at the height of the front of the chest. All factors are C1, the waveform C2.

The waveform is not a sinusoid: inspiration is active and shorter (about 40 % of the cycle),
expiration passive and longer, with a short pause at rest; each cycle's length and depth vary by
a few percent (seeded), as real breathing does. Its value, slope and curvature are zero at the
start of every cycle, so cycles of different lengths join smoothly.

Ground truth moves with the field: a point of the skin at rest position ``p`` is at
``p + d(p, t)`` at time ``t``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from formats.config import ConfigTable
from formats.geometry import check_transform, invert, transform_points
from simulator.bodies.errors import BodyError

FloatArray = npt.NDArray[np.float64]

_HORIZON_CYCLES: Final = 4096
"""Cycles precomputed per field; at 20 breaths/min that is over three hours before it repeats."""


@dataclass(frozen=True, kw_only=True)
class BreathingParams:
    """One subject's quiet breathing.

    Attributes
    ----------
    rate_bpm : float
        Breaths per minute (mean over cycles).
    chest_anterior_mm, abdomen_anterior_mm : float
        Peak forward motion of the upper chest and of the abdomen.
    chest_up_mm : float
        Peak motion of the upper chest towards the head.
    lateral_mm : float
        Peak outward motion of the flanks.
    inspiration_fraction : float
        Share of a cycle spent breathing in.
    pause_fraction : float
        Share of a cycle resting at the end of expiration.
    variability : float
        Relative cycle-to-cycle spread (one SD) of cycle length and depth.
    phase_s : float
        Time into the first cycle at ``t = 0``.
    seed : int
        Seed of the cycle-to-cycle variation.

    """

    rate_bpm: float = 15.0
    chest_anterior_mm: float = 4.0
    abdomen_anterior_mm: float = 4.0
    chest_up_mm: float = 2.0
    lateral_mm: float = 1.5
    inspiration_fraction: float = 0.4
    pause_fraction: float = 0.1
    variability: float = 0.05
    phase_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        checks = (
            ("rate_bpm", 4.0, 40.0),
            ("chest_anterior_mm", 0.0, 20.0),
            ("abdomen_anterior_mm", 0.0, 20.0),
            ("chest_up_mm", 0.0, 20.0),
            ("lateral_mm", 0.0, 10.0),
            ("inspiration_fraction", 0.2, 0.6),
            ("pause_fraction", 0.0, 0.3),
            ("variability", 0.0, 0.2),
        )
        for name, lo, hi in checks:
            value = getattr(self, name)
            if not (math.isfinite(value) and lo <= value <= hi):
                raise BodyError(
                    f"breathing {name} = {value!r} is outside {lo:g}..{hi:g} "
                    "(quiet breathing: 12-20 /min, 3-5 mm forward, 1-2 mm sideways)"
                )
        if self.inspiration_fraction + self.pause_fraction > 0.85:
            raise BodyError(
                f"inspiration ({self.inspiration_fraction}) and pause ({self.pause_fraction}) "
                "leave no time to breathe out; keep their sum at most 0.85"
            )

    @classmethod
    def sample(cls, seed: int) -> BreathingParams:
        """Quiet breathing of one subject drawn from the published ranges."""
        rng = np.random.default_rng([seed, 7])
        chest = float(rng.uniform(3.0, 5.0))
        return cls(
            rate_bpm=float(rng.uniform(12.0, 20.0)),
            chest_anterior_mm=chest,
            abdomen_anterior_mm=float(rng.uniform(3.0, 5.0)),
            chest_up_mm=chest * float(rng.uniform(0.4, 0.7)),
            lateral_mm=float(rng.uniform(1.0, 2.0)),
            inspiration_fraction=float(rng.uniform(0.35, 0.45)),
            pause_fraction=float(rng.uniform(0.05, 0.15)),
            phase_s=float(rng.uniform(0.0, 5.0)),
            seed=seed,
        )

    def as_dict(self) -> dict[str, float | int]:
        """JSON-ready parameters."""
        return dict(asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, float | int]) -> BreathingParams:
        """Inverse of :meth:`as_dict` (unknown keys are an error)."""
        return ConfigTable("breathing", error=BodyError).build(cls, data)


def _smootherstep(t: FloatArray) -> FloatArray:
    """Quintic ease 0 -> 1 with zero first and second derivatives at both ends (C2)."""
    c = np.clip(t, 0.0, 1.0)
    out: FloatArray = c * c * c * (c * (6.0 * c - 15.0) + 10.0)
    return out


def _plateau(y: FloatArray, lo: float, hi: float, ramp: float) -> FloatArray:
    """1 on [lo, hi], falling smoothly (C1) to 0 over ``ramp`` on either side."""
    up = np.clip((y - (lo - ramp)) / ramp, 0.0, 1.0)
    down = np.clip(((hi + ramp) - y) / ramp, 0.0, 1.0)
    out: FloatArray = (up * up * (3 - 2 * up)) * (down * down * (3 - 2 * down))
    return out


@dataclass(frozen=True, kw_only=True)
class BreathingAnchors:
    """Where the body's chest and abdomen are (body frame, metres), which shapes the field.

    Attributes
    ----------
    nipple_y, navel_y : float
        Levels of the nipple line and the navel.
    support_z : float
        Height of the bed plane (no motion at or below it).
    front_z : float
        Height of the front of the chest above which the motion is full.
    half_width : float
        Half the chest breadth; the lateral motion reaches its peak there.

    """

    nipple_y: float
    navel_y: float
    support_z: float
    front_z: float
    half_width: float

    def as_dict(self) -> dict[str, float]:
        """JSON-ready values."""
        return {k: float(v) for k, v in asdict(self).items()}


class BreathingField:
    """The breathing displacement of a placed body (``simulator.scene.DisplacementField``).

    Points are given in ``base`` (the scene's frame); the field is defined in the body frame
    through ``T_base_body``. Static points such as the bed get zero displacement.
    """

    def __init__(
        self, params: BreathingParams, anchors: BreathingAnchors, T_base_body: npt.ArrayLike
    ) -> None:
        self.params = params
        self.anchors = anchors
        self.T_base_body = check_transform(T_base_body, name="T_base_body")
        self._T_body_base = invert(self.T_base_body)
        rng = np.random.default_rng([params.seed, 11])
        period = 60.0 / params.rate_bpm
        spread = rng.standard_normal((2, _HORIZON_CYCLES))
        lengths = period * np.clip(1.0 + params.variability * spread[0], 0.5, 1.5)
        self._depths = np.clip(1.0 + params.variability * spread[1], 0.5, 1.5)
        self._starts = np.concatenate([[0.0], np.cumsum(lengths)])
        self._lengths = lengths

    @property
    def horizon_s(self) -> float:
        """Length of the precomputed cycle sequence; the motion repeats after it."""
        return float(self._starts[-1])

    def waveform(self, t_s: npt.ArrayLike) -> FloatArray:
        """``w(t)`` in [0, ~1.15]: 0 at rest (end of expiration), about 1 at full inspiration."""
        p = self.params
        t = (np.asarray(t_s, dtype=np.float64) + p.phase_s) % self.horizon_s
        k = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, len(self._lengths) - 1)
        phase = (t - self._starts[k]) / self._lengths[k]
        ti = p.inspiration_fraction
        te = 1.0 - p.pause_fraction
        rise = _smootherstep(phase / ti)
        fall = 1.0 - _smootherstep((phase - ti) / (te - ti))
        out: FloatArray = np.where(phase < ti, rise, fall) * self._depths[k]
        return out

    def amplitude_body(self, points_body: npt.ArrayLike) -> FloatArray:
        """Peak displacement (N, 3), metres, of body-frame rest points (at ``w = 1``)."""
        P = np.asarray(points_body, dtype=np.float64).reshape(-1, 3)
        a, p = self.anchors, self.params
        span = max(a.nipple_y - a.navel_y, 0.05)
        y = P[:, 1] - a.nipple_y
        chest = _plateau(y, -0.15 * span, 0.5 * span, 0.35 * span)
        belly = _plateau(y, -1.3 * span, -0.6 * span, 0.35 * span)
        height = np.clip((P[:, 2] - a.support_z) / max(a.front_z - a.support_z, 0.05), 0.0, 1.0)
        h = height * height * (3.0 - 2.0 * height)
        out = np.zeros_like(P)
        out[:, 2] = 1e-3 * (p.chest_anterior_mm * chest + p.abdomen_anterior_mm * belly) * h
        out[:, 1] = 1e-3 * p.chest_up_mm * chest * h
        side = np.clip(P[:, 0] / a.half_width, -1.0, 1.0)
        out[:, 0] = 1e-3 * p.lateral_mm * np.clip(chest + belly, 0.0, 1.0) * h * side
        return out

    def displacement_body(self, points_body: npt.ArrayLike, t_s: float) -> FloatArray:
        """Displacement (N, 3) in the body frame of body-frame rest points at time ``t_s``."""
        out: FloatArray = self.amplitude_body(points_body) * float(self.waveform(t_s))
        return out

    def displacement(self, points: npt.NDArray[np.float64], t_s: float) -> FloatArray:
        """Displacement (N, 3) in ``base`` of ``base``-frame rest points at time ``t_s``."""
        body = transform_points(self._T_body_base, points)
        out: FloatArray = self.displacement_body(body, t_s) @ self.T_base_body[:3, :3].T
        return out
