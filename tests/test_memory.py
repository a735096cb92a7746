"""The memory a run needs, estimated before it starts."""

import pytest

from drake_formation import cli, memory
from drake_formation.scenario import load_scenario

HUGE = [
    "robots.count=100000",
    "robots.mass=1",
    "formation.coupling=curve_frame",
    "duration=0.01",
]


def _scenario(*overrides):
    return load_scenario(name="paper_sync", overrides=list(overrides))


def test_the_estimate_grows_with_the_robots_the_run_and_the_build():
    small = _scenario("robots.count=100", "robots.mass=1")
    large = _scenario("robots.count=200", "robots.mass=1")
    assert 0 < memory.run_bytes(small) < memory.run_bytes(large)
    assert memory.run_bytes(_scenario("duration=20")) > memory.run_bytes(_scenario())
    per_robot = _scenario("robots.count=100", "robots.mass=1", "build=per_robot")
    assert memory.run_bytes(per_robot) > memory.run_bytes(small)
    # The paper's run: well under a laptop's memory.
    assert memory.run_bytes(_scenario()) < 2**30


def test_a_run_this_machine_cannot_hold_is_refused_before_work(
    capsys, tmp_path, monkeypatch
):
    # Before: 156 s of work, then MemoryError: std::bad_alloc.
    monkeypatch.setattr(memory, "available_bytes", lambda: 24.0 * 2**30)
    argv = ["simulate", "paper_sync", *(a for o in HUGE for a in ("--set", o))]
    code = cli.main([*argv, "--output", str(tmp_path / "run.npz")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith(
        "drake-formation: error: robots.count = 100000: the run needs about 34.1 GiB"
    )
    assert "this machine has 24.0 GiB available" in err
    assert not (tmp_path / "run.npz").exists()


def test_where_the_machine_cannot_tell_nothing_is_refused(monkeypatch):
    monkeypatch.setattr(memory, "available_bytes", lambda: None)
    memory.check_memory(_scenario(*HUGE))
    monkeypatch.setattr(memory, "available_bytes", lambda: 24.0 * 2**30)
    memory.check_memory(_scenario())
    with pytest.raises(ValueError, match=r"robots\.count = 100000"):
        memory.check_memory(_scenario(*HUGE))


def test_this_machine_reports_its_memory():
    available = memory.available_bytes()
    assert available is None or 0 < available < 2**50
