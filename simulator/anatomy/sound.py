"""How loud a sound source under the chest wall is at a point of the skin: the sound law.

No source gives a dB-per-cm attenuation of heart sounds or the radius of a good listening area
(``anatomy.md``), so the law is built from two plain effects and *chosen* coefficients
(``docs/anatomy-model.md``). A source (a valve, a lung zone) sits ``depth`` below the skin: the
chest wall's thickness plus how far the source lies behind the inner wall. At a skin point a
distance ``d`` along the skin from the point right above it, the path is ``r = sqrt(d^2 +
depth^2)`` and the amplitude, relative to the best point of a reference body, is

    a(d) = (depth_ref / r) * 10 ** (-(TISSUE * (wall - wall_ref) + OBLIQUE * (r - depth)) / 20)

* ``depth_ref / r``: spherical spreading from the source;
* ``TISSUE`` dB/mm: the straight path through a chest wall thicker than the reference's
  (heart sounds are weaker in people with a higher BMI: S1 r = -0.42, S2 r = -0.50);
* ``OBLIQUE`` dB/mm: the extra path of an oblique ray, which crosses air-filled lung before it
  reaches the wall (why each valve has its own area on the chest).

The *listening area* of a site is the region of the skin within 3 dB of its best: the radius
where ``a(d) / a(0)`` falls to ``10 ** (-3 / 20)``; it grows with depth.
"""

from __future__ import annotations

from typing import Final

import numpy as np
import numpy.typing as npt

TISSUE_DB_PER_MM: Final = 0.1
"""*Chosen*: 1 dB/cm through the chest wall."""
OBLIQUE_DB_PER_MM: Final = 0.3
"""*Chosen*: 3 dB/cm of extra path for an oblique ray (lung between the source and the wall)."""
REFERENCE_CHEST_WALL_MM: Final = 42.0
"""The reference body: a man of average chest-wall thickness (42 mm at the 2nd ICS, CT)."""
AREA_DB: Final = 3.0
"""A listening area holds the skin within this many dB of the site's best."""


def relative_amplitude(
    distance_mm: npt.ArrayLike, source_depth_mm: npt.ArrayLike, chest_wall_mm: npt.ArrayLike
) -> npt.NDArray[np.float64]:
    """Amplitude of a source at a skin point, relative to the reference body's best point.

    Parameters
    ----------
    distance_mm : array_like
        Along the skin from the point right above the source.
    source_depth_mm : array_like
        How far the source lies behind the inner chest wall.
    chest_wall_mm : array_like
        Chest-wall thickness there.

    Returns
    -------
    ndarray
        The amplitude factor, broadcast over the inputs.

    """
    d = np.asarray(distance_mm, dtype=np.float64)
    source = np.asarray(source_depth_mm, dtype=np.float64)
    wall = np.asarray(chest_wall_mm, dtype=np.float64)
    depth = wall + source
    r = np.hypot(d, depth)
    loss_db = TISSUE_DB_PER_MM * (wall - REFERENCE_CHEST_WALL_MM) + OBLIQUE_DB_PER_MM * (r - depth)
    out: npt.NDArray[np.float64] = (REFERENCE_CHEST_WALL_MM + source) / r * 10.0 ** (-loss_db / 20)
    return out


def area_radius_mm(source_depth_mm: float, chest_wall_mm: float) -> float:
    """Radius of the skin region within :data:`AREA_DB` of the best (bisection, to 0.01 mm)."""
    best = float(relative_amplitude(0.0, source_depth_mm, chest_wall_mm))
    edge = best * 10.0 ** (-AREA_DB / 20.0)
    lo, hi = 0.0, 1000.0
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        if float(relative_amplitude(mid, source_depth_mm, chest_wall_mm)) > edge:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
