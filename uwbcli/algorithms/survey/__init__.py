"""survey: anchor positions from anchor-anchor ranges (:mod:`.mds`: robust pair statistics, classical MDS,
frame, least-squares refinement) and from walks (:mod:`.problem`, :mod:`.joint`: selfcal's sparse problem with
the anchors as unknowns), and what is observable (:mod:`.observe`). See docs/survey.md."""
