"""The clinician's review page: see the planned sites, adjust them, approve or reject.

``auscult review SESSION`` serves it on loopback (:mod:`review.server`); ``--static``
writes the same views as one read-only HTML file (:mod:`review.static_report`). What the
page shows comes from the processing outputs (:mod:`review.inputs`,
:mod:`review.quality`); what the clinician changes is kept as an edit list
(:mod:`review.plan`), re-projected onto the reconstructed surface
(:mod:`review.reprojection`) and, on approval, saved as a new targets revision
(:mod:`review.revision`) that an approval signed by :mod:`replay.approval` names
(:mod:`review.decision`). ``docs/review.md`` describes the page and its safeguards.
"""
