"""Pictures of simulated runs.

- :mod:`~drake_formation.plots.figures`: the paper's figures as data, and
  :func:`~drake_formation.plots.figures.generate`, which simulates, draws
  and writes them with the measured table.
- :mod:`~drake_formation.plots.kinds`: one drawing routine per kind of
  figure (formation, errors, per-robot series).
- :mod:`~drake_formation.plots.animation`: Meshcat HTML and GIF animations.
- :mod:`~drake_formation.plots.common`: robot colours, nearest log rows and
  the desired curve, shared by all of the above and the notebooks.
"""
