"""Property-based tests (hypothesis) across modules.

1. Derivatives: every schedule profile, and the superellipse formation's
   desired trajectory and coupling (both couplings), agree with central
   finite differences over random valid parameters.
2. Symmetry: the fleet law is equivariant under relabelling the robots
   around the ring (a rotation of the robot axis) and under reversing the
   ring's order (a reflection: forces equal, sync errors negated and moved
   by one robot).
3. Robustness: `drake-formation simulate` on mutated valid scenarios (deleted
   keys, wrong types, extreme and non-finite numbers, long lists, dotted
   --set overrides) either runs (exit 0; or 3, a runaway stopped early; a
   .npz written) or exits 2 with one line on stderr and no traceback.
"""

import contextlib
import copy
import io
import math
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from drake_formation import cli
from drake_formation.model import graphs, law
from drake_formation.model.formation import FormationError, SuperellipseFormation
from drake_formation.model.schedules import PROFILES, Schedule
from drake_formation.run import check_scenario
from drake_formation.scenario import ScenarioError, load_scenario, scenario_to_yaml

FAST = settings(max_examples=150, deadline=None)


def _finite(low, high):
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


def _central(f, t, h):
    """(f(t + h) - f(t - h)) / 2h; its error is h^2 f''' / 6 plus rounding."""
    return (f(t + h) - f(t - h)) / (2.0 * h)


# ---------------------------------------------------------------------------
# 1. Derivatives against finite differences.


@st.composite
def schedules(draw, low, high, rates=(0.05, 5.0)):
    """A schedule between values in [low, high], any profile."""
    profile = draw(st.sampled_from(PROFILES))
    initial = draw(_finite(low, high))
    if profile == "constant":
        return Schedule(initial=initial)
    final = draw(_finite(low, high))
    return Schedule(initial, final, profile, draw(_finite(*rates)))


@FAST
@given(
    schedule=schedules(-10.0, 10.0, rates=(0.01, 30.0)),
    t=_finite(0.0, 20.0),
)
def test_schedule_derivatives_match_finite_differences(schedule, t):
    _, x1, x2 = schedule.evaluate(t)
    assert schedule.evaluate(0.0)[0] == pytest.approx(schedule.initial, abs=1e-12)
    delta = abs(schedule.final_value() - schedule.initial)
    rate = schedule.rate
    # h * rate <= 1e-3: truncation is below ~1e-7 |delta| rate^k; the
    # rounding of x(t +- h) is below ~1e-16 |x| / h.
    h = 1e-3 / max(rate, 1.0)
    scale = max(abs(schedule.initial), abs(schedule.final_value()), 1.0)
    rounding = 1e3 * np.finfo(float).eps * scale / h
    np.testing.assert_allclose(
        x1,
        _central(lambda s: schedule.evaluate(s)[0], t, h),
        rtol=0,
        atol=1e-5 * delta * rate + rounding,
    )
    np.testing.assert_allclose(
        x2,
        _central(lambda s: schedule.evaluate(s)[1], t, h),
        rtol=0,
        atol=1e-5 * delta * rate**2 + rounding * rate,
    )


@st.composite
def off_axis_phase(draw):
    """An angle schedule (rad) kept inside one quadrant, >= 5 deg off the axes."""
    quadrant = draw(st.integers(0, 3))
    low, high = np.radians(90 * quadrant + 5), np.radians(90 * quadrant + 85)
    return draw(schedules(low, high))


@st.composite
def formations(draw):
    n = draw(st.integers(1, 5))
    return SuperellipseFormation(
        a=draw(schedules(0.5, 5.0)),
        b=draw(schedules(0.5, 5.0)),
        m=draw(schedules(0.2, 1.9)),
        phases=[draw(off_axis_phase()) for _ in range(n)],
        center_x=draw(schedules(-3.0, 3.0)),
        center_y=draw(schedules(-3.0, 3.0)),
        coupling=draw(st.sampled_from(("inverse_shape", "curve_frame"))),
    )


@FAST
@given(formation=formations(), t=_finite(1e-3, 5.0))
def test_formation_derivatives_match_finite_differences(formation, t):
    h = 1e-4
    at = [formation.reference(t + k * h) for k in (-2, -1, 0, 1, 2)]

    def rate(name):
        # Five-point central difference: truncation h^4 x^(5) / 30, so even
        # a sharply curved rounded rectangle (m << 1) is differentiated to
        # well inside the tolerance (three points once missed by 1.03e-5).
        x = [getattr(r, name) for r in at]
        return (x[0] - 8 * x[1] + 8 * x[3] - x[4]) / (12 * h)

    now = at[2]
    for value, first, second in (
        ("q_desired", "v_desired", "a_desired"),
        ("c", "c_dot", "c_ddot"),
    ):
        x, x1, x2 = (getattr(now, name) for name in (value, first, second))
        # The rounding of x / h stays below 1e-5 of the largest of |x|,
        # |x'|, |x''| (rates <= 5 / s).
        scale = max(np.max(np.abs(x)), np.max(np.abs(x1)), np.max(np.abs(x2)), 1.0)
        np.testing.assert_allclose(
            x1,
            rate(value),
            rtol=0,
            atol=1e-5 * scale,
            err_msg=f"{first} vs central differences of {value}",
        )
        np.testing.assert_allclose(
            x2,
            rate(first),
            rtol=0,
            atol=1e-5 * scale,
            err_msg=f"{second} vs central differences of {first}",
        )


# ---------------------------------------------------------------------------
# 2. The law under relabelling of the robots.


@st.composite
def fleet_inputs(draw):
    """Random law inputs for n robots (a leading time axis of 2), a random
    active mask and random links (ring, chain, or several broken links)."""
    n = draw(st.integers(3, 8))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    shape = (2, n)

    def vectors(scale=1.0):
        return scale * rng.standard_normal((*shape, 2))

    # Couplings well away from singular: identity-dominated 2x2 matrices.
    c = 2.0 * np.eye(2) + 0.5 * rng.standard_normal((*shape, 2, 2))
    inputs = dict(
        e=vectors(),
        e_dot=vectors(),
        v_desired=vectors(),
        a_desired=vectors(),
        v=vectors(),
        c=c,
        c_dot=rng.standard_normal((*shape, 2, 2)),
        c_ddot=rng.standard_normal((*shape, 2, 2)),
        w=vectors(0.1),
        mass_estimate=rng.uniform(0.5, 2.0, (*shape, 2)),
        active=rng.random(shape) < 0.8,
        link_next=(rng.random(n) < 0.8).astype(float),
        K_r=rng.uniform(50.0, 150.0, n),
    )
    gains = dict(
        beta=draw(_finite(0.0, 20.0)),
        Lambda=draw(_finite(0.1, 40.0)),
        K_eps=draw(_finite(0.0, 20.0)),
        adaptation_gain=draw(_finite(0.0, 2.0)),
    )
    return n, inputs, gains


# The robot axis of each input: -2 for vectors and per-robot pairs, -3 for
# 2x2 matrices, -1 for per-robot scalars.
_ROBOT_AXIS = dict(
    e=-2,
    e_dot=-2,
    v_desired=-2,
    a_desired=-2,
    v=-2,
    c=-3,
    c_dot=-3,
    c_ddot=-3,
    w=-2,
    mass_estimate=-2,
    active=-1,
    link_next=-1,
    K_r=-1,
)


def _relabel(inputs, order):
    """Robot j of the result is robot order[j] of ``inputs``."""
    return {
        name: np.take(value, order, axis=_ROBOT_AXIS[name])
        for name, value in inputs.items()
    }


def _control(inputs, gains):
    # A ring whose link from robot i to i+1 is link_next[i].
    inputs = dict(inputs)
    link_next = inputs.pop("link_next")
    graph = graphs.neighbor_graph(len(link_next), "ring")._replace(
        link=np.stack([np.roll(link_next, 1), link_next], axis=1),
        edge_link=link_next,
    )
    return law.fleet_synchronous_control(**inputs, graph=graph, **gains)


@FAST
@given(data=fleet_inputs(), k=st.integers(1, 7))
def test_law_is_equivariant_under_rotating_the_ring(data, k):
    n, inputs, gains = data
    order = (np.arange(n) + k) % n
    out = _control(inputs, gains)
    rotated = _control(_relabel(inputs, order), gains)
    for name in out._fields:
        np.testing.assert_allclose(
            getattr(rotated, name),
            np.take(getattr(out, name), order, axis=-2),
            rtol=1e-12,
            atol=1e-12,
            err_msg=name,
        )


@FAST
@given(data=fleet_inputs())
def test_law_is_symmetric_under_reversing_the_ring(data):
    # Reversed, robot j is robot n-1-j; its "next" link is the old link
    # between n-2-j and n-1-j, i.e. link_next[n-2-j]. s_i = 2 z_i - z_{i+1}
    # - z_{i-1} (weighted by the links) is symmetric in the two neighbours,
    # so forces, s, M hat' and rho reverse with the robots; eps_i = z_i -
    # z_{i+1} changes sign and belongs to the other link: eps'_j =
    # -eps_{n-2-j}.
    n, inputs, gains = data
    order = np.arange(n)[::-1]
    reversed_inputs = _relabel(inputs, order)
    reversed_inputs["link_next"] = inputs["link_next"][(n - 2 - np.arange(n)) % n]
    out = _control(inputs, gains)
    mirrored = _control(reversed_inputs, gains)
    for name in ("force", "integral_rate", "mass_rate", "rho"):
        np.testing.assert_allclose(
            getattr(mirrored, name),
            np.take(getattr(out, name), order, axis=-2),
            rtol=1e-12,
            atol=1e-12,
            err_msg=name,
        )
    np.testing.assert_allclose(
        mirrored.sync_error,
        -np.take(out.sync_error, (n - 2 - np.arange(n)) % n, axis=-2),
        rtol=1e-12,
        atol=1e-12,
    )


# ---------------------------------------------------------------------------
# 3. The command on mutated scenarios.

# Small valid scenarios (4 robots, 0.1 s): one with every per-robot list,
# faults, abandonment, noise and network; a differential-drive one with
# curve_frame, chain, adaptation, saturation and the fleet build; and a
# continuous-mode one.
BASES = {
    "sampled": """
duration: 0.1
robots:
  count: 4
  drive: point_mass
  mass: [1.0, 1.2, 0.8, 1.1]
  rotational_inertia: 0.1
  wheel_radius: 0.0975
  half_wheel_base: 0.165
  initial_position: [[2.0, 0.0], [0.0, 1.0], [-2.0, 0.0], [0.0, -1.0]]
  initial_heading_deg: [0.0, 90.0, 180.0, 270.0]
formation:
  a: {initial: 2.0}
  b: {initial: 1.0}
  m: {initial: 1.0, final: 0.125, profile: exponential, rate: 1.0}
  phase_deg: [45.0, 135.0, 225.0, {initial: 315.0}]
  center_x: 0.0
  center_y: {initial: 0.0, final: 0.5, profile: rational, rate: 2.0}
  coupling: inverse_shape
  axis_tolerance_deg: 1.0
controller:
  mode: sampled
  period: 0.005
  topology: ring
  beta: 15.0
  Lambda: 35.0
  K_eps: 10.0
  K_r: [120.0, 120.0, 100.0, 120.0]
  k_p: 10.0
  k_v: 10.0
  heading_deadband: 0.001
  adaptation_gain: 0.0
  initial_mass_estimate: []
  rotational_inertia_estimate: 0.1
planner:
  faults: [{robot: 1, time: 0.05, actuator_gain: 0.5}]
  abandon: [{robot: 2, time: 0.06}]
measurement: {position_noise: 0.001, velocity_noise: 0.0}
network:
  delay_steps: 1
  drops: [{robot: 0, neighbor: next, start: 0.02, end: 0.04}]
  link_timeout: 0.01
runaway_position_error: 100.0
simulator_config: {}
log_period: 0.01
random_seed: 0
build: per_robot
""",
    "differential_drive": """
duration: 0.1
robots:
  count: 4
  drive: differential_drive
  mass: 9.0
  rotational_inertia: [0.1, 0.11, 0.12, 0.13]
  wheel_radius: 0.0975
  half_wheel_base: 0.165
  initial_heading_deg: 10.0
  max_force: [50.0, 50.0, 50.0, 50.0]
  max_heading_torque: 5.0
formation:
  a: {initial: 1.5, final: 2.0, profile: exponential, rate: 1.0}
  b: 1.0
  m: {initial: 1.0, final: 0.5, profile: rational, rate: 1.0}
  phase_deg:
    - {initial: 10.0, final: 100.0, profile: exponential, rate: 0.5}
    - 120.0
    - 200.0
    - 300.0
  coupling: curve_frame
controller:
  mode: sampled
  period: 0.01
  topology: chain
  K_r: 60.0
  adaptation_gain: 0.5
  initial_mass_estimate: [8.0, 8.0, 10.0, 9.0]
planner:
  faults: [{robot: 3, time: 0.02, actuator_gain: 0.0}]
log_period: 0.02
build: fleet
""",
    "continuous": """
duration: 0.1
robots:
  count: 4
  mass: 1.0
formation:
  a: {initial: 2.0, final: 1.0, profile: rational, rate: 1.0}
  b: 1.0
  m: 1.0
controller:
  mode: continuous
  topology: ring
simulator_config:
  integration_scheme: runge_kutta3
  max_step_size: 0.01
  accuracy: 1.0e-4
log_period: 0.01
""",
}
_RAW = {name: yaml.safe_load(text) for name, text in BASES.items()}

WRONG_TYPES = ["fast", [1, 2], {"x": 1}, True, None]
EXTREME_NUMBERS = [
    0,
    -1,
    0.5,
    3,
    1e300,
    -1e300,
    1e-300,
    -1e-300,
    math.nan,
    math.inf,
    -math.inf,
    1e9,
    1e-9,
    2**31,
    2**63,
    10**30,
    -(10**30),
    10**400,  # beyond the float range
]
# --set VALUE texts (YAML).
SET_VALUES = [
    "fast",
    "[1, 2]",
    "{x: 1}",
    "true",
    "null",
    "''",
    "0",
    "-1",
    "3",
    "1e300",
    "-1e-300",
    ".nan",
    ".inf",
    "-.inf",
    "1e9",
    str(10**30),
    str(10**400),
    "[" + ", ".join(["1.0"] * 1000) + "]",
    "[[1, 2]]",
    "!Uniform {min: 0, max: 1}",
    "{initial: 1, final: 2, profile: rational, rate: 1e9}",
]

values = st.one_of(
    st.sampled_from(WRONG_TYPES),
    st.sampled_from(EXTREME_NUMBERS),
    st.floats(),
    st.integers(),
    st.text(max_size=8),
)


def _paths(node, prefix=()):
    """Every key path below ``node`` (tuples of keys and list indices)."""
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, list):
        items = enumerate(node)
    else:
        return
    for key, child in items:
        yield (*prefix, key)
        yield from _paths(child, (*prefix, key))


def _parent(raw, path):
    node = raw
    for key in path[:-1]:
        node = node[key]
    return node


@st.composite
def mutations(draw, raw):
    """Applies 1 to 3 random mutations to a copy of ``raw``; returns the
    mutated raw scenario, --set overrides and a description."""
    raw = copy.deepcopy(raw)
    overrides, steps = [], []
    for _ in range(draw(st.integers(1, 3))):
        paths = sorted(_paths(raw), key=repr)
        kind = draw(
            st.sampled_from(("delete", "replace", "scale", "long list", "--set"))
        )
        if kind == "--set" or not paths:
            keys = sorted(
                {".".join(p) for p in paths if all(isinstance(k, str) for k in p)}
            )
            key = draw(
                st.sampled_from([*keys, "robots.colour", "formation.a.initial.x"])
            )
            override = f"{key}={draw(st.sampled_from(SET_VALUES))}"
            overrides.append(override)
            steps.append(f"--set {override[:60]}")
            continue
        path = draw(st.sampled_from(paths))
        parent, key = _parent(raw, path), path[-1]
        if kind == "delete":
            del parent[key]
            steps.append(f"delete {path}")
        elif kind == "replace":
            # A copy: WRONG_TYPES holds a list and a mapping that a later
            # mutation would otherwise change for every later example.
            parent[key] = copy.deepcopy(draw(values))
            steps.append(f"{path} = {parent[key]!r:.60}")
        elif kind == "scale":
            # A nearby value, most often still valid: exercises the runs.
            old = parent[key]
            # (Not an int beyond the float range, such as 10**400 from
            # WRONG_TYPES: Python cannot multiply it by a float.)
            if (
                isinstance(old, int | float)
                and not isinstance(old, bool)
                and abs(old) < 1e300
            ):
                parent[key] = old * draw(st.sampled_from((0.5, 0.9, 1.1, 2.0)))
            steps.append(f"{path} = {parent[key]!r:.60}")
        else:
            old = parent[key]
            item = (old[0] if old else 0.0) if isinstance(old, list) else old
            parent[key] = [copy.deepcopy(item) for _ in range(1000)]
            steps.append(f"{path} = [{item!r:.40}] * 1000")
    return raw, overrides, "; ".join(steps)


class _HangError(Exception):
    pass


@contextlib.contextmanager
def _time_limit(seconds):
    """Raises _HangError in the main thread after ``seconds`` (POSIX only)."""
    if not hasattr(signal, "setitimer"):
        yield
        return

    def alarm(signum, frame):
        raise _HangError(f"no exit within {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _numbers(node, prefix=""):
    """{dotted path: number} of the plain data of a scenario."""
    if isinstance(node, dict):
        out = {}
        for key, child in node.items():
            out.update(_numbers(child, f"{prefix}.{key}"))
        return out
    if isinstance(node, list):
        out = {}
        for k, child in enumerate(node):
            out.update(_numbers(child, f"{prefix}[{k}]"))
        return out
    if isinstance(node, int | float) and not isinstance(node, bool):
        return {prefix: float(node)}
    return {}


# libyaml's dumper when PyYAML has it: a list of 1000 lists of 1000 numbers
# takes 16 s with the pure-Python one.
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class _TaggedLoader(yaml.SafeLoader):
    """Reads !Gaussian {...} and the other distribution tags as mappings."""


_TaggedLoader.add_multi_constructor(
    "!", lambda loader, suffix, node: loader.construct_mapping(node)
)
_PLAIN_BASES = {}


def _plain(scenario):
    return yaml.load(scenario_to_yaml(scenario), Loader=_TaggedLoader)


def _affordable(scenario, base_name):
    """Whether a valid scenario runs in well under a second, so the test can
    run it. A long or large run (a deleted duration or robots.count brings
    back 10 s or 20 robots) is valid but not run here. A continuous run's
    cost also grows with the stiffness (gains over masses, schedule rates,
    accuracy), so continuous runs are only run near the base scenario."""
    ctrl, config = scenario.controller, scenario.simulator_config
    if scenario.robots.count > 6 or scenario.duration > 0.25:
        return False
    if ctrl.mode == "sampled":
        if config.use_error_control or config.integration_scheme not in (
            "runge_kutta2",
            "runge_kutta3",
            "explicit_euler",
        ):
            return False
        step = min(ctrl.period, config.max_step_size)
        return scenario.robots.count * scenario.duration / step <= 200
    base = _PLAIN_BASES.setdefault(
        base_name, _numbers(_plain(load_scenario(data=BASES[base_name])))
    )
    mine = _numbers(_plain(scenario))
    for path, number in mine.items():
        reference = base.get(path)
        if reference is None or number == reference:
            continue
        if reference == 0 or not 0.1 <= number / reference <= 10:
            return False
    return config.integration_scheme == "runge_kutta3" and config.accuracy >= 1e-5


def _check_command(tmp_path, capfd, base_name, raw, overrides, description):
    """Runs `drake-formation simulate` in this process and checks the exit;
    returns what happened, in words."""
    scenario_file = tmp_path / "scenario.yaml"
    output = tmp_path / "run.npz"
    output.unlink(missing_ok=True)
    scenario_file.write_text(yaml.dump(raw, Dumper=_DUMPER), encoding="utf-8")
    try:
        scenario = load_scenario(scenario_file, overrides=overrides)
    except ScenarioError:
        scenario = None
    if scenario is not None and not _affordable(scenario, base_name):
        try:
            check_scenario(scenario)
        except FormationError:
            pass
        return "valid, too long to run here: formation checked only"
    argv = ["simulate", str(scenario_file), "--output", str(output), "--quiet"]
    for override in overrides:
        argv += ["--set", override]
    capfd.readouterr()
    with _time_limit(20):
        try:
            code = cli.main(argv)
        except SystemExit as error:  # argparse's usage errors
            code = error.code
    out, err = capfd.readouterr()
    lines = err.splitlines()
    context = f"{description}\nexit {code}\nstderr: {err}\nstdout: {out[-500:]}"
    assert "Traceback" not in err, context
    if code == 0:
        assert output.is_file() and err == "", context
        # A complete run is finite (the run stops, exit 3, otherwise).
        with np.load(output) as result:
            for name in ("q", "v", "theta", "omega", "force", "lyapunov"):
                assert np.all(np.isfinite(result[name])), f"{name}: {context}"
    elif code == 3:
        assert output.is_file(), context
        assert len(lines) == 1, context
        assert lines[0].startswith("drake-formation: run stopped early"), context
    else:
        assert code == 2, context
        assert len(lines) == 1, context
        assert lines[0].startswith("drake-formation: error: "), context
    return f"exit {code}"


def _mutated_command_property(tmp_path, capfd, data):
    base_name = data.draw(st.sampled_from(sorted(BASES)), label="base")
    raw, overrides, description = data.draw(mutations(_RAW[base_name]))
    event(_check_command(tmp_path, capfd, base_name, raw, overrides, description))


_COMMAND = dict(
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@settings(max_examples=120, **_COMMAND)
@given(data=st.data())
def test_mutated_scenarios_run_or_exit_2_with_one_line(tmp_path, capfd, data):
    _mutated_command_property(tmp_path, capfd, data)


@pytest.mark.slow
@pytest.mark.filterwarnings("error::RuntimeWarning")
@settings(max_examples=1000, **_COMMAND)
@given(data=st.data())
def test_many_mutated_scenarios_run_or_exit_2_with_one_line(tmp_path, capfd, data):
    _mutated_command_property(tmp_path, capfd, data)


@pytest.mark.parametrize("base_name", sorted(BASES))
def test_the_base_scenarios_run(tmp_path, capfd, base_name):
    scenario = load_scenario(data=BASES[base_name])
    assert _affordable(scenario, base_name)
    outcome = _check_command(
        tmp_path, capfd, base_name, _RAW[base_name], [], "the base"
    )
    assert outcome == "exit 0"


# Inputs that once ended in a traceback, a hang or a MemoryError.
SUBPROCESS_CASES = [
    ("sampled", ["duration=1e9"], "controller.period must be >= duration / 1e+07"),
    ("sampled", ["controller.period=1e-300"], "controller.period must be in"),
    ("continuous", ["formation.a.rate=1e300"], "formation.a.rate must be in"),
    ("sampled", ["formation.m=1e9"], "robot 0's c is not finite"),
    ("sampled", [f"network.delay_steps={10**30}"], "network.delay_steps must be <="),
    ("continuous", [f"robots.mass={10**400}"], "robots.mass must be finite"),
]


@pytest.mark.parametrize(("base_name", "overrides", "message"), SUBPROCESS_CASES)
def test_bad_inputs_in_a_subprocess_print_one_line(
    tmp_path, base_name, overrides, message
):
    scenario_file = tmp_path / "scenario.yaml"
    scenario_file.write_text(BASES[base_name], encoding="utf-8")
    argv = [sys.executable, "-m", "drake_formation.cli", "simulate"]
    argv += [str(scenario_file), "--output", str(tmp_path / "run.npz"), "--quiet"]
    for override in overrides:
        argv += ["--set", override]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("drake-formation: error: "), done.stderr
    assert message in lines[0], lines[0]


# The limits that keep a run computable (drake_formation.scenario._LARGEST
# and the others): one line naming the field and the value.
LIMITS = [
    ("robots: {mass: 1e-10}", ["robots.mass must be in [1e-09, 1e+09]", "1e-10"]),
    ("controller: {K_eps: 2e9}", ["controller.K_eps must be in", "2000000000.0"]),
    (
        "robots: {initial_heading_deg: -2e9}",
        ["robots.initial_heading_deg", "-2000000000.0"],
    ),
    ("robots: {count: 100001, mass: 1}", ["robots.count must be <= 100000", "100001"]),
    ("duration: 1e6", ["controller.period must be >= duration / 1e+07", "0.005"]),
    (
        "controller: {mode: continuous}\nsimulator_config: {max_step_size: 1e-7}",
        ["simulator_config.max_step_size must be >= duration / 1e+07", "1e-07"],
    ),
    (
        "robots: {count: 60000, mass: 1}",
        ["robots.count x duration / controller.period must be <= 1e+08", "60000"],
    ),
    ("simulator_config: {start_time: 1}", ["simulator_config.start_time", "1.0"]),
    ("simulator_config: {target_realtime_rate: 1e-6}", ["target_realtime_rate"]),
    ("log_period: 20", ["log_period must be <= duration = 10.0", "20.0"]),
    ("network: {delay_steps: 2001}", ["network.delay_steps must be <= ", "2001"]),
    (
        "planner: {faults: [{robot: 1, time: 1, actuator_gain: 0},"
        " {robot: 1, time: 1, actuator_gain: 1}]}",
        ["planner.faults[1].time", "planner.faults[0]", "1.0"],
    ),
]


@pytest.mark.parametrize(("text", "expected"), LIMITS)
def test_computability_limits_name_the_field(text, expected):
    with pytest.raises(ScenarioError) as info:
        load_scenario(data=text)
    message = str(info.value)
    assert "\n" not in message
    for part in expected:
        assert part in message, message


def test_a_formation_that_underflows_is_refused():
    scenario = load_scenario(data="duration: 1\nformation: {m: 1e9}")
    with pytest.raises(FormationError, match="robot 0's c is not finite at t = 0"):
        check_scenario(scenario)


def _command(argv):
    """Runs cli.main in this process; returns (exit code, stderr lines)."""
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(argv)
    return code, stderr.getvalue().splitlines()


def _alias_bomb(levels):
    """YAML of a few hundred bytes whose robots.mass expands to 10^levels
    numbers (YAML aliases of aliases)."""
    lines = ["_a0: &a0 [" + ", ".join(["1.0"] * 10) + "]"]
    for k in range(1, levels):
        lines.append(f"_a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 10) + "]")
    return "\n".join([*lines, "bomb:", f"  robots: {{mass: *a{levels - 1}}}", ""])


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (_alias_bomb(9), "robots.mass[0] must be a number, got [[[["),
        (b"\xff\xfe" + bytes(range(256)), "not UTF-8 text"),
        ("duration: 0.1\n" + "#" * 1_000_001 + "\n", "must be at most 1,000,000"),
    ],
    ids=["alias bomb", "not UTF-8", "too large"],
)
def test_unreadable_files_exit_2_quickly(tmp_path, content, message):
    scenario_file = tmp_path / "scenario.yaml"
    if isinstance(content, str):
        content = content.encode("utf-8")
    scenario_file.write_bytes(content)
    argv = ["simulate", str(scenario_file), "--output", str(tmp_path / "run.npz")]
    with _time_limit(10):
        code, lines = _command(argv)
    assert code == 2 and len(lines) == 1 and message in lines[0], lines


@pytest.mark.parametrize(
    "overrides",
    [["formation.m=300"], ["robots.mass=1e-9", "controller.K_r=1e9"]],
    ids=["huge m", "stiff"],
)
def test_an_integrator_failure_is_one_line(tmp_path, overrides):
    scenario_file = tmp_path / "scenario.yaml"
    scenario_file.write_text(BASES["continuous"], encoding="utf-8")
    argv = ["simulate", str(scenario_file), "--output", str(tmp_path / "run.npz")]
    for override in overrides:
        argv += ["--set", override]
    # The integrator gives up ("step smaller than minimum allowed"): the run
    # stops like a runaway, exit 3, one line, the partial result written.
    with _time_limit(20):
        code, lines = _command(argv)
    assert code in (2, 3) and len(lines) == 1, lines
    assert code == 2 or "integrator failed" in lines[0], lines


def test_a_valid_run_in_a_subprocess_writes_the_result(tmp_path):
    scenario_file = tmp_path / "scenario.yaml"
    scenario_file.write_text(BASES["differential_drive"], encoding="utf-8")
    output = tmp_path / "run.npz"
    argv = [sys.executable, "-m", "drake_formation.cli", "simulate"]
    argv += [str(scenario_file), "--output", str(output), "--quiet"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert output.is_file()
