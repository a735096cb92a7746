"""drake_formation: synchronized formation control of mobile robots in Drake.

A model of D. Sun, C. Wang, W. Shang, G. Feng, "A Synchronization Approach to
Trajectory Tracking of Multiple Mobile Robots While Maintaining Time-Varying
Formations", IEEE Trans. Robotics 25(5):1074-1086, 2009.

Typical use::

    from drake_formation import load_scenario, simulate

    result = simulate(load_scenario(name="paper_sync"))

The public API: :func:`load_scenario` (:mod:`drake_formation.scenario`),
:func:`build_diagram` (:mod:`drake_formation.build`; its ``.diagram`` is the
Drake Diagram), :func:`add_formation` (the closed loop in a DiagramBuilder of
one's own, with an external force input per robot), :func:`simulate`
(:mod:`drake_formation.run`), :class:`Result`
(:mod:`drake_formation.result`) and :func:`linearize`
(:mod:`drake_formation.linearization`: the closed loop linearized in
either mode). They are imported on first use, so that
``import drake_formation.model`` stays free of Drake.
"""

import importlib

__version__ = "0.2.0"

_API = {
    "load_scenario": "drake_formation.scenario",
    "load_scenarios": "drake_formation.scenario",
    "Scenario": "drake_formation.scenario",
    "ScenarioError": "drake_formation.scenario",
    "build_diagram": "drake_formation.build",
    "add_formation": "drake_formation.build",
    "simulate": "drake_formation.run",
    "Result": "drake_formation.result",
    "linearize": "drake_formation.linearization",
}

__all__ = ["__version__", *_API]


def __getattr__(name):
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'drake_formation' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
