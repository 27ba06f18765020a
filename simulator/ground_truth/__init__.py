"""Ground truth of simulated sessions: true landmarks, true sites, the true surface.

``compute_ground_truth(placed)`` places the anatomical map's sites on a placed body's true mesh
with the shared definition of ``formats.sitemap``; ``write_ground_truth`` writes
``ground_truth.json`` (schema: ``docs/ground-truth.md``) and ``ground_truth_surface.ply`` beside
a simulated session; ``load_ground_truth`` reads and validates them.
"""

from simulator.ground_truth.files import (
    distance_to_surface_m,
    load_ground_truth,
    load_true_surface,
    write_ground_truth,
)
from simulator.ground_truth.model import (
    GroundTruth,
    GroundTruthError,
    SurfaceRef,
    TrueSite,
    compute_ground_truth,
)
from simulator.ground_truth.schema import (
    ground_truth_from_dict,
    ground_truth_to_dict,
)

__all__ = [
    "GroundTruth",
    "GroundTruthError",
    "SurfaceRef",
    "TrueSite",
    "compute_ground_truth",
    "distance_to_surface_m",
    "ground_truth_from_dict",
    "ground_truth_to_dict",
    "load_ground_truth",
    "load_true_surface",
    "write_ground_truth",
]
