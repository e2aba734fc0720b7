"""Sweeps: a grid of runs from a sweep file (:mod:`~fuzzyctl.sweep.spec`), run in parallel
(:mod:`~fuzzyctl.sweep.run`), tabulated and plotted (:mod:`~fuzzyctl.sweep.plots`)."""
