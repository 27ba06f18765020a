"""The clinician's review page: see the planned sites, adjust them, approve or reject.

``auscult review SESSION`` serves it on loopback (:mod:`auscult.review.server`); ``--static``
writes the same views as one read-only HTML file (:mod:`auscult.review.static_report`). What the
page shows comes from the processing outputs (:mod:`auscult.review.inputs`,
:mod:`auscult.review.quality`); what the clinician changes is kept as an edit list
(:mod:`auscult.review.plan`), re-projected onto the reconstructed surface
(:mod:`auscult.review.reprojection`) and, on approval, saved as a new targets revision
(:mod:`auscult.review.revision`) that an approval signed by :mod:`replay.approval` names
(:mod:`auscult.review.decision`). ``docs/review.md`` describes the page and its safeguards.
"""
