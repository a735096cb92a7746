"""Tests of the package's public API (drake_formation/__init__.py)."""

import importlib.metadata
import subprocess
import sys

import pytest

import drake_formation


def test_the_public_api_is_importable_from_the_top():
    from drake_formation import Result, build_diagram, load_scenario, simulate

    scenario = load_scenario(name="paper_sync", overrides=["duration=0.02"])
    built = build_diagram(scenario)
    assert built.diagram.get_name() == "formation"
    result = simulate(scenario)
    assert isinstance(result, Result)
    assert result.q.shape == (5, 20, 2)


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="has no attribute 'simulat'"):
        drake_formation.simulat  # noqa: B018


def test_the_version_is_the_installed_distribution_version():
    assert drake_formation.__version__ == importlib.metadata.version("drake-formation")


def test_the_model_imports_no_drake():
    code = (
        "import sys, drake_formation.model.law, drake_formation.model.formation, "
        "drake_formation.model.events, drake_formation.model.schedules, "
        "drake_formation.model.jet, drake_formation.model.components, "
        "drake_formation.model.graphs, drake_formation.model.steering, "
        "drake_formation.model.drives, drake_formation.model.stability, "
        "drake_formation.model.saturation; print('pydrake' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"
