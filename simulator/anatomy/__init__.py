"""Anatomical truth of a simulated body, independent of the estimator's map.

Per body a rib cage is drawn from published statistics (:mod:`simulator.anatomy.thorax`); from
it every site's true listening point on the skin with its listening area
(:mod:`simulator.anatomy.sites`), and the sound sources the virtual stethoscope hears
(:mod:`simulator.anatomy.sources`, by the law of :mod:`simulator.anatomy.sound`; imported from
its module, not from here, because it speaks the stethoscope's ``Listening``, which uses the
law). The model, its parameters and their sources: ``docs/anatomy-model.md``.
"""

from simulator.anatomy.sites import AcousticSite, acoustic_sites, site_layout, thorax_of
from simulator.anatomy.sound import area_radius_mm, relative_amplitude
from simulator.anatomy.thorax import Covariates, Thorax, draw_thorax

__all__ = [
    "AcousticSite",
    "Covariates",
    "Thorax",
    "acoustic_sites",
    "area_radius_mm",
    "draw_thorax",
    "relative_amplitude",
    "site_layout",
    "thorax_of",
]
