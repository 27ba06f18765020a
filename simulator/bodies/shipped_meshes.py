"""The MakeHuman body meshes shipped inside the package (``simulator/bodies/data/makehuman``).

Package data, so ``--body makehuman`` and the benchmarks work from an installed package without
the project's external test data. CC0 1.0; provenance and licence in that folder's README.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

MAKEHUMAN_DIR: Final = Path(__file__).resolve().parent / "data" / "makehuman"
"""The folder of the meshes and their ``*_landmarks.json``."""

MAKEHUMAN_MESHES: Final = ("mh_male_young.ply", "mh_female_young.ply", "mh_neutral.ply")
"""The shipped meshes; the first is the default body."""

MAKEHUMAN_MALE: Final = MAKEHUMAN_DIR / MAKEHUMAN_MESHES[0]
"""The default MakeHuman body (male, young, average build)."""
