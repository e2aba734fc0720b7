"""Studies built on the runner: what the paper shows, and what it never tried.

* :mod:`~fuzzyctl.studies.paper`: Section 6 reproduced (Figs. 3-8, the IAE table), with
  :mod:`~fuzzyctl.studies.steps` (the integration step, chosen in the open and checked),
  :mod:`~fuzzyctl.studies.figures` and :mod:`~fuzzyctl.studies.survival` (Ex. 1's IAFC
  from random initialisations);
* :mod:`~fuzzyctl.studies.physics`: the controllers on MuJoCo physics variants
  (:mod:`~fuzzyctl.studies.physics_variants`), run as a sweep (:mod:`fuzzyctl.sweep.run`);
* :mod:`~fuzzyctl.outputs.tables`: the table cells and files they share.

Every rollout goes through :func:`fuzzyctl.runner.rollout`.
"""
