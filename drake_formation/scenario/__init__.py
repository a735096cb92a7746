"""Scenarios, the package's contract: the typed schema (:mod:`.schema`),
loading from files, bundles and overrides (:mod:`.load`) and the range
checks (:mod:`.validate`). Every error is a :class:`ScenarioError` whose one
line names the field's dotted path and the bad value."""

from drake_formation.scenario._common import ScenarioError
from drake_formation.scenario.draws import (
    GAIN_DRAWS,
    PER_ROBOT_DRAWS,
    draw_uncertainty,
    has_uncertainty,
)
from drake_formation.scenario.load import (
    list_bundled_scenarios,
    list_scenarios,
    load_scenario,
    load_scenarios,
    scenario_to_yaml,
    select_scenarios,
)
from drake_formation.scenario.schema import *  # noqa: F403
from drake_formation.scenario.schema import __all__ as _schema_names
from drake_formation.scenario.validate import validate

__all__ = [
    *_schema_names,
    "GAIN_DRAWS",
    "PER_ROBOT_DRAWS",
    "ScenarioError",
    "draw_uncertainty",
    "has_uncertainty",
    "list_bundled_scenarios",
    "list_scenarios",
    "load_scenario",
    "load_scenarios",
    "scenario_to_yaml",
    "select_scenarios",
    "validate",
]
