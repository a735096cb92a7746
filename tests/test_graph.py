"""Any connected undirected graph (controller.topology: graph), with the ring
and the chain as special cases (docs/equations.md section 11.13)."""

import numpy as np
import pytest

from drake_formation import cli
from drake_formation import montecarlo as mc
from drake_formation.analysis import metrics
from drake_formation.build import build_diagram
from drake_formation.model import graphs, law
from drake_formation.run import simulate
from drake_formation.scenario import ScenarioError, load_scenario

RING4 = [[0, 1], [1, 2], [2, 3], [3, 0]]
# The ring with a chord: robots 0 and 2 have three neighbours, 1 and 3 two.
CHORD4 = [*RING4, [0, 2]]
COMPARED = ("q", "v", "theta", "force", "sync_error", "measured_sync_error", "lyapunov")


def _graph(small_scenario, edges, *overrides):
    return small_scenario(
        "controller.topology=graph", f"controller.edges={edges}", *overrides
    )


def _incidence(n, edges):
    """B (n, m): +1 at an edge's first robot, -1 at its second."""
    B = np.zeros((n, len(edges)))
    for k, (i, j) in enumerate(edges):
        B[i, k], B[j, k] = 1.0, -1.0
    return B


def test_a_ring_given_as_edges_gets_the_rings_slots():
    ring = graphs.neighbor_graph(5, "ring")
    given = graphs.neighbor_graph(5, "graph", [[i, (i + 1) % 5] for i in range(5)])
    for a, b in zip(ring, given, strict=True):
        np.testing.assert_array_equal(a, b)


def test_graph_sync_errors_are_the_incidence_and_laplacian_products():
    # s = B eps = L z with eps = B^T z (eq. 8 on any graph), from an
    # incidence matrix built here, independently of the slots.
    rng = np.random.default_rng(4)
    n = 6
    edges = [[0, 1], [2, 1], [1, 3], [3, 4], [4, 5], [5, 0], [2, 5], [0, 3]]
    graph = graphs.neighbor_graph(n, "graph", edges)
    z, z_dot = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    neighbors = [
        (z[index], z_dot[index], link)
        for index, link in zip(graph.neighbor.T, graph.link.T, strict=True)
    ]
    eps, s, s_dot = law.sync_errors(z, z_dot, neighbors, graph.slot_owned())
    ordered = [list(edge) for edge in graph.edges]
    B = _incidence(n, ordered)
    laplacian = B @ B.T
    np.testing.assert_allclose(s, laplacian @ z, atol=1e-12)
    np.testing.assert_allclose(s_dot, laplacian @ z_dot, atol=1e-12)
    edge_eps = B.T @ z
    # Per robot: the sum of the edges it is the first robot of.
    np.testing.assert_allclose(eps, np.maximum(B, 0.0) @ edge_eps, atol=1e-12)
    per_edge = law.fleet_sync_errors(
        e=z, c=np.tile(np.eye(2), (n, 1, 1)), active=np.ones(n), graph=graph
    )
    np.testing.assert_allclose(per_edge, edge_eps, atol=1e-15)
    assert sorted(map(sorted, ordered)) == sorted(map(sorted, edges))


@pytest.mark.parametrize("build", ["fleet", "per_robot"])
def test_a_ring_given_as_edges_reproduces_the_ring_exactly(small_scenario, build):
    noise = ["measurement.position_noise=0.002", "measurement.velocity_noise=0.01"]
    ring = simulate(small_scenario(f"build={build}", *noise))
    given = simulate(_graph(small_scenario, RING4, f"build={build}", *noise))
    for name in COMPARED:
        np.testing.assert_array_equal(getattr(given, name), getattr(ring, name), name)
    np.testing.assert_array_equal(given.edges, ring.edges)


def test_both_builds_agree_on_a_graph_with_noise_and_a_virtual_robot(small_scenario):
    extra = [
        "measurement.position_noise=0.002",
        "measurement.velocity_noise=0.01",
        "planner.abandon=[{robot: 2, time: 0.2}]",
    ]
    fleet = simulate(_graph(small_scenario, CHORD4, "build=fleet", *extra))
    per_robot = simulate(_graph(small_scenario, CHORD4, "build=per_robot", *extra))
    for name in COMPARED:
        np.testing.assert_array_equal(
            getattr(per_robot, name), getattr(fleet, name), name
        )
    assert fleet.sync_error.shape[1] == 5
    np.testing.assert_array_equal(fleet.edges, [[0, 1], [0, 2], [1, 2], [2, 3], [3, 0]])
    # Robot 0 reads robots 3 (its edge [3, 0]), then 1 and 2 (its own).
    robot = build_diagram(_graph(small_scenario, CHORD4, "build=per_robot")).robots[0]
    names = [robot.get_input_port(k).get_name() for k in range(robot.num_input_ports())]
    assert [name for name in names if name.startswith("neighbor_state")] == [
        "neighbor_state_3",
        "neighbor_state_1",
        "neighbor_state_2",
    ]


def test_the_chord_changes_the_run(small_scenario):
    # A weak robot 0 lags; the chord [0, 2] couples it to robot 2 too (the
    # symmetric start alone gives every robot the same c e, so s = 0 on any
    # graph).
    weak = "planner.faults=[{robot: 0, time: 0.0, actuator_gain: 0.3}]"
    ring = simulate(small_scenario(weak))
    chord = simulate(_graph(small_scenario, CHORD4, weak))
    assert not np.allclose(ring.force, chord.force)
    assert np.linalg.norm(chord.position_error[-1], axis=-1).max() < 0.5 * (
        np.linalg.norm(chord.position_error, axis=-1).max()
    )


def test_lyapunov_function_is_non_increasing_on_a_graph_in_continuous_mode(
    small_scenario,
):
    # Theorem 1 on any connected graph (section 11.13): V with one eps term
    # per edge does not increase under the continuous law.
    # Unequal masses (known to the law) make the robots' errors differ.
    scenario = _graph(
        small_scenario,
        CHORD4,
        "robots.mass=[1.0, 3.0, 1.5, 2.0]",
        "controller.mode=continuous",
        "controller.heading_deadband=1",
        "simulator_config.accuracy=1e-7",
        "log_period=0.01",
    )
    result = simulate(scenario)
    V = result.lyapunov
    assert np.abs(result.sync_error).max() > 1e-3  # the edges' terms matter
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < 0.5 * V[0]


def test_a_batched_graph_study_gives_the_rows_of_one_sample_per_simulator(tmp_path):
    study_text = """
small:
  duration: 0.3
  robots: {count: 4, mass: [1.0, 1.2, 1.4, 1.6]}
  controller: {topology: graph, edges: [[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]]}
  measurement: {position_noise: 0.001}
  random_seed: 7
  uncertainty:
    mass_scale: !Uniform {min: 0.8, max: 1.2}
    initial_position_offset: !Gaussian {mean: 0.0, stddev: 0.01}
"""
    study = mc.make_study(load_scenario(data=study_text), samples=3)
    mc.run_serial(study, str(tmp_path / "batched"), batch=3)
    mc.run_serial(study, str(tmp_path / "single"), batch=1)
    rows = [mc.read_results(str(tmp_path / kind)) for kind in ("batched", "single")]
    metrics = list(mc.METRICS)
    columns = ["sample", "status", *metrics]
    batched, single = (
        r.sort_values("sample")[columns].reset_index(drop=True) for r in rows
    )
    assert (batched["status"] == "ok").all()
    np.testing.assert_allclose(
        batched[metrics].to_numpy(float),
        single[metrics].to_numpy(float),
        rtol=1e-9,
    )


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["controller.edges=[[0, 1], [1, 4], [2, 3], [3, 0]]"],
            "controller.edges[1][1]",
        ),
        (["controller.edges=[[0, 1], [1, 1], [2, 3], [3, 0]]"], "two different robots"),
        (["controller.edges=[[0, 1], [1, 0], [2, 3], [3, 0]]"], "not already given"),
        (["controller.edges=[[0, 1], [2, 3]]"], "must connect every robot"),
        (["controller.edges=[[0, 1, 2]]"], "controller.edges[0]"),
        (["controller.edges=[]"], "controller.edges"),
    ],
)
def test_bad_graphs_are_refused(small_scenario, overrides, message):
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[")):
        small_scenario("controller.topology=graph", *overrides)


def test_edges_without_the_graph_topology_are_refused(small_scenario):
    with pytest.raises(ScenarioError, match=r"controller\.edges is read only"):
        small_scenario(f"controller.edges={RING4}")


def test_a_graph_with_dropped_ring_links_is_refused(small_scenario):
    with pytest.raises(ScenarioError, match=r"network\.drops"):
        _graph(
            small_scenario,
            RING4,
            "network.drops=[{robot: 0, neighbor: next, start: 0.1, end: 0.2}]",
        )


def test_a_disconnected_graph_exits_2_with_one_line(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    settings = ["robots.count=4", "robots.mass=1.0", "controller.topology=graph"]
    settings.append("controller.edges=[[0, 1], [2, 3]]")
    argv = ["simulate", "--scenario", "paper_sync"]
    for setting in settings:
        argv += ["--set", setting]
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert "controller.edges must connect every robot" in err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_graph_diagrams_draw_the_chords_and_cut_to_three_robots(small_scenario):
    from drake_formation import drawings

    scenario = _graph(small_scenario, CHORD4)
    overview = drawings.overview_dot(scenario)
    # The chord robot_0 - robot_2 is drawn like the ring's edges.
    assert '"robot_0" -> "robot_2"' in overview or '"robot_2" -> "robot_0"' in overview
    variant = drawings.three_robot_variant(scenario)
    assert variant.controller.edges == [[0, 1], [1, 2], [0, 2]]
    drawings.full_depth_dot(scenario)  # the 3-robot variant builds


# planner.repair (docs/equations.md section 11.14).


def test_repaired_links_close_the_ring_around_abandoned_robots():
    graph = graphs.neighbor_graph(6, "ring", repairable=[2, 3])
    active = np.ones(6)
    np.testing.assert_array_equal(graph.repaired(active).edge_link, graph.edge_link)
    active[[2, 3]] = 0.0
    repaired = graph.repaired(active)
    linked = {
        tuple(e)
        for e, link in zip(graph.edges, repaired.edge_link, strict=True)
        if link
    }
    assert linked == {(0, 1), (4, 5), (5, 0), (1, 4)}
    # Robot 1 reads robot 4 now, through the two abandoned robots.
    row = dict(zip(graph.neighbor[1], repaired.link[1], strict=True))
    assert row[4] == 1.0 and row[2] == 0.0 and row[0] == 1.0
    # Without the repair the topology stays as it is.
    assert not graphs.neighbor_graph(6, "ring").repair


def test_a_repaired_graph_links_every_pair_of_neighbours_of_the_gap():
    # The star's centre abandoned: its three leaves link to each other.
    graph = graphs.neighbor_graph(4, "graph", [[0, 1], [0, 2], [0, 3]], repairable=[0])
    active = np.array([0.0, 1.0, 1.0, 1.0])
    repaired = graph.repaired(active)
    linked = {
        tuple(e)
        for e, link in zip(graph.edges, repaired.edge_link, strict=True)
        if link
    }
    assert linked == {(1, 2), (1, 3), (2, 3)}


def test_repair_without_an_abandonment_changes_nothing(small_scenario):
    # Detection that never triggers: every robot may be abandoned, so every
    # robot has slots for all the others, all of them unlinked.
    extra = [
        "planner.detect_position_error=100",
        "measurement.position_noise=0.002",
        "measurement.velocity_noise=0.01",
    ]
    plain = simulate(small_scenario(*extra))
    repaired = simulate(small_scenario(*extra, "planner.repair=true"))
    # w is the sum of the links' integrals now: the same to rounding.
    for name in ("q", "v", "theta", "force", "integral", "lyapunov"):
        a, b = getattr(repaired, name), getattr(plain, name)
        np.testing.assert_allclose(
            a, b, rtol=0, atol=1e-12 * np.abs(b).max(), err_msg=name
        )
    ring = [list(e) for e in plain.edges]
    assert [list(e) for e in repaired.edges[: len(ring)]] == ring
    assert len(repaired.edges) == len(ring) + 2  # [0, 2] and [1, 3]
    np.testing.assert_array_equal(repaired.sync_error[:, len(ring) :], 0.0)
    assert not repaired.edge_active[:, len(ring) :].any()


@pytest.mark.parametrize("build", ["fleet", "per_robot"])
def test_repair_keeps_the_others_converging_after_an_abandonment(small_scenario, build):
    # Robot 1 fails at 0.05 s and is abandoned at 0.2 s; robots 0 and 2
    # link to each other from then on.
    events = [
        "duration=1.5",
        f"build={build}",
        "planner.faults=[{robot: 1, time: 0.05, actuator_gain: 0.0}]",
        "planner.abandon=[{robot: 1, time: 0.2}]",
        "planner.repair=true",
    ]
    result = simulate(small_scenario(*events))
    edges = [tuple(e) for e in result.edges]
    assert edges[-1] == (0, 2)  # the repair's edge, after the ring's
    late = result.t > 0.2
    assert result.edge_active[late][:, edges.index((0, 2))].all()
    assert not result.edge_active[late][:, edges.index((1, 2))].any()
    others = np.linalg.norm(result.position_error[:, [0, 2, 3]], axis=-1).max(axis=1)
    assert others[-1] < 0.1 * others[late].max()
    sync = np.linalg.norm(result.sync_error, axis=-1) * result.edge_active
    assert sync[-1].max() < 0.1 * sync[late].max()
    if build == "per_robot":
        fleet = simulate(small_scenario(*events[:1], *events[2:]))
        for name in COMPARED:
            np.testing.assert_array_equal(getattr(result, name), getattr(fleet, name))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["controller.mode=continuous"], "planner.repair needs controller.mode"),
        (
            ["controller.anti_windup=conditional", "robots.max_force=50"],
            "planner.repair cannot be combined with controller.anti_windup",
        ),
    ],
)
def test_repair_refuses_what_it_cannot_do(small_scenario, overrides, message):
    with pytest.raises(ScenarioError, match=message):
        small_scenario("planner.repair=true", *overrides)


def test_a_two_robot_graph_reads_its_one_neighbour_with_noise(small_scenario):
    extra = [
        "robots.count=2",
        "controller.topology=graph",
        "controller.edges=[[0, 1]]",
        "measurement.position_noise=0.001",
        "formation.coupling=curve_frame",
    ]
    fleet = simulate(small_scenario(*extra))
    per_robot = simulate(small_scenario(*extra, "build=per_robot"))
    for name in COMPARED:
        np.testing.assert_array_equal(getattr(per_robot, name), getattr(fleet, name))
    assert fleet.complete


def test_a_repair_links_the_ends_of_a_chain_through_abandoned_robots():
    graph = graphs.neighbor_graph(5, "chain", repairable=[1, 2, 3])
    repaired = graph.repaired(np.array([1.0, 0.0, 0.0, 0.0, 1.0]))
    linked = {
        tuple(e)
        for e, link in zip(graph.edges, repaired.edge_link, strict=True)
        if link
    }
    assert linked == {(4, 0)}  # the chain's cut link, now linked


def test_repair_without_an_abandonment_keeps_a_chains_metrics(small_scenario):
    extra = ["controller.topology=chain", "planner.detect_position_error=100"]
    plain = metrics.summary(simulate(small_scenario(*extra)))
    repaired = metrics.summary(simulate(small_scenario(*extra, "planner.repair=true")))
    for name, value in plain.items():
        assert repaired[name] == pytest.approx(value, rel=1e-12, abs=1e-15), name


@pytest.mark.parametrize("edges", [[[0, 1], [0, 2], [0, 3]], CHORD4])
def test_the_error_figure_draws_one_sync_line_per_edge(small_scenario, edges):
    from drake_formation.plots import kinds

    result = simulate(_graph(small_scenario, edges, "duration=0.1"))
    fig = kinds.error_figure(result, "a graph")
    sync_axes = fig.axes[2]  # row (b), x
    assert len(sync_axes.get_lines()) == len(edges)
