"""Pure functions of simulated runs (:class:`~drake_formation.result.Result`).

- :mod:`~drake_formation.analysis.metrics`: error norms, peaks, RMS values,
  settling times, minimum distances, a Monte Carlo sample's figures.
- :mod:`~drake_formation.analysis.experiments`: heading errors and wheel
  torques of differential-drive runs (Section V).
- :mod:`~drake_formation.analysis.tables`: the table of measured figures and
  its CSV and Markdown.
"""
