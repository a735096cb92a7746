"""Monte Carlo studies: sampling, rows, Dask (embedded and a real scheduler),
interruption and resumption, failures, summaries."""

import json
import os
import platform
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from drake_formation import montecarlo as mc
from drake_formation.scenario import (
    ScenarioError,
    Uncertainty,
    load_scenario,
    scenario_to_yaml,
)

STUDY = """
small:
  duration: 0.3
  robots: {count: 4, mass: [1.0, 1.2, 1.4, 1.6]}
  random_seed: 7
  uncertainty:
    mass_scale: !Uniform {min: 0.8, max: 1.2}
    initial_position_offset: !Gaussian {mean: 0.0, stddev: 0.01}
    initial_heading_offset_deg: !Uniform {min: -5, max: 5}
    actuator_gain: !Uniform {min: 0.9, max: 1.0}
    controller:
      beta: !Uniform {min: 10, max: 20}
"""
COMPARED = [
    c
    for c in ("variant", "sample", "seed", "status", "error", *mc.METRICS, "converged")
]


def _scenario(text=STUDY):
    return load_scenario(data=text)


def _rows(folder):
    frame = mc.read_results(str(folder))
    return frame.sort_values(["variant", "sample"]).reset_index(drop=True)


def test_samples_are_reproducible_and_concrete():
    scenario = _scenario()
    a, drawn_a = mc.sample_scenario(scenario, 3)
    b, drawn_b = mc.sample_scenario(scenario, 3)
    c, _ = mc.sample_scenario(scenario, 4)
    assert a == b and drawn_a == drawn_b
    assert a != c
    nominal = np.array([1.0, 1.2, 1.4, 1.6])
    np.testing.assert_allclose(a.masses(), nominal * drawn_a["mass_scale"])
    # The controller keeps the nominal masses.
    np.testing.assert_allclose(a.initial_mass_estimates(), nominal)
    assert 10 <= a.controller.beta <= 20 and a.controller.beta == drawn_a["beta"]
    assert [f.time for f in a.planner.faults] == [0.0] * 4
    np.testing.assert_allclose(
        [f.actuator_gain for f in a.planner.faults], drawn_a["actuator_gain"]
    )
    assert drawn_a["seed"] == mc.sample_seed(7, 3)
    assert load_scenario(data=scenario_to_yaml(a)).uncertainty == Uncertainty()


def test_invalid_draw_raises_a_scenario_error():
    scenario = _scenario(
        STUDY.replace(
            "!Uniform {min: 0.8, max: 1.2}", "!UniformDiscrete {values: [0.0]}"
        )
    )
    with pytest.raises(ScenarioError, match=r"robots.mass\[0\] must be > 0"):
        mc.sample_scenario(scenario, 0)


def test_embedded_cluster_matches_a_serial_run(tmp_path):
    study = mc.make_study(_scenario(), samples=4, compare=["controller.K_eps=0"])
    reports = []
    with mc.dask_client(workers=2) as client:
        mc.run_study(
            study,
            str(tmp_path / "dask"),
            client=client,
            on_progress=lambda done, total: reports.append(done),
        )
        assert reports == sorted(reports) and reports[-1] == 8
        # The workers draw the summary's figures: the bytes drawn here.
        drawn = mc.write_summary(str(tmp_path / "dask"), client=client)
    mc.run_serial(study, str(tmp_path / "serial"))
    plots = sorted((tmp_path / "dask" / "plots").iterdir())
    assert [p.stem for p in plots] == sorted(mc.METRICS)
    remote = {p.name: p.read_bytes() for p in plots}
    assert mc.write_summary(str(tmp_path / "dask")) == drawn
    assert {p.name: p.read_bytes() for p in plots} == remote
    dask_rows, serial_rows = _rows(tmp_path / "dask"), _rows(tmp_path / "serial")
    assert len(dask_rows) == 8 and (dask_rows["status"] == "ok").all()
    pd.testing.assert_frame_equal(dask_rows[COMPARED], serial_rows[COMPARED])
    # Paired: the variant ran on the same draws as the baseline.
    base = dask_rows[dask_rows["variant"] == "baseline"].reset_index(drop=True)
    other = dask_rows[dask_rows["variant"] == "controller.K_eps=0"].reset_index(
        drop=True
    )
    for column in ("seed", "drawn_mass_scale", "drawn_beta"):
        assert list(map(str, base[column])) == list(map(str, other[column]))
    # One sample re-run alone reproduces its row exactly.
    job = next(j for j in study.jobs() if j["index"] == 2)
    row = mc.run_sample(job)
    stored = base.iloc[2]
    for name in mc.METRICS:
        assert row[name] == stored[name], name


def test_the_local_cluster_leaves_this_process_environment_as_it_was():
    before = dict(os.environ)
    with mc.dask_client(workers=1) as client:
        (worker,) = client.run(lambda: os.environ.get("MALLOC_ARENA_MAX")).values()
        assert worker == "1"  # the workers' own setting (one glibc heap)
        assert dict(os.environ) == before
    assert dict(os.environ) == before


FORKING = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="workers are forked on Linux only"
)


@FORKING
def test_the_local_cluster_forks_its_workers_from_the_worker_server():
    """Not spawned by this process: forked by the server, which imported
    the package before (a spawned worker's parent is this process)."""
    assert mc.start_worker_server()
    with mc.dask_client(workers=1) as client:
        (parent,) = client.run(os.getppid).values()
    assert parent != os.getpid()


@FORKING
def test_the_worker_server_starts_with_the_workers_environment():
    """As the command starts it, first thing in a new process: Dask's
    thread limits and one glibc heap are in the server's own environment
    (a forked worker's libraries were set up there), this process's own
    environment is left as it was."""
    script = (
        "import os, psutil\n"
        "from drake_formation import montecarlo\n"
        "before = dict(os.environ)\n"
        "assert montecarlo.start_worker_server()\n"
        "assert dict(os.environ) == before\n"
        "for child in psutil.Process().children():\n"
        "    if 'forkserver' in ' '.join(child.cmdline()):\n"
        "        print(repr(child.environ()))\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    env.pop("MALLOC_ARENA_MAX", None)
    done = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    server = eval(done.stdout.strip())  # the dict's repr
    for key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        assert server.get(key) == "1", key
    assert server.get("MALLOC_ARENA_MAX") == "1"
    assert "MALLOC_TRIM_THRESHOLD_" not in server


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.cluster
def test_a_real_dask_scheduler_gives_the_same_rows(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli"]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    processes = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--no-dashboard",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
    ]
    del dask
    try:
        from dask.distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                client = Client(address, timeout=2)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        for _ in range(2):
            processes.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "distributed.cli.dask_worker",
                        address,
                        "--nthreads",
                        "1",
                        "--no-dashboard",
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    env=env,
                )
            )
        client.wait_for_workers(2, timeout=60)
        assert len(client.scheduler_info()["workers"]) == 2
        client.close()
        study = mc.make_study(_scenario(), samples=3)
        mc.run_study(study, str(tmp_path / "remote"), scheduler=address, batch=2)
        mc.run_serial(study, str(tmp_path / "serial"))
        pd.testing.assert_frame_equal(
            _rows(tmp_path / "remote")[COMPARED], _rows(tmp_path / "serial")[COMPARED]
        )
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            process.wait(timeout=30)


def _command(*argv):
    return [sys.executable, "-m", "drake_formation.cli", "montecarlo", *argv]


@pytest.mark.cluster
def test_interrupted_study_resumes_with_every_sample_once(tmp_path):
    # Long enough that a Ctrl-C at the first batch's rows leaves most to
    # run: the batches of shorter runs finished within 0.1 s of each other,
    # before the signal was handled.
    samples = 24
    scenario = tmp_path / "study.yaml"
    scenario.write_text(STUDY.replace("duration: 0.3", "duration: 4.0"))
    folder = tmp_path / "out"
    argv = [
        str(scenario),
        "--samples",
        str(samples),
        "--output-dir",
        str(folder),
        "--workers",
        "1",
        "--batch",
        "2",
        "--quiet",
    ]
    process = subprocess.Popen(
        _command(*argv),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A suite started in the background (`cmd &`) ignores SIGINT, and a
        # child would inherit that and never see the Ctrl-C.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    results = folder / "results"
    deadline = time.monotonic() + 120
    # A written batch (3 rows): a file being written is a hidden temporary.
    while not (results.is_dir() and len(list(results.glob("[!.]*.parquet"))) >= 1):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    partial = len(mc.read_results(str(folder)))
    assert 2 <= partial < samples
    again = subprocess.run(
        _command(*argv, "--resume"),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert again.returncode == 0, again.stderr
    rows = mc.read_results(str(folder))
    assert sorted(rows["sample"]) == list(range(samples))
    assert (rows["status"] == "ok").all()


def test_failed_samples_are_recorded_and_the_study_completes(tmp_path):
    text = STUDY.replace(
        "!Uniform {min: 0.8, max: 1.2}",
        "!UniformDiscrete {values: [1, 1, 1, 1, 1, 1, 1, 0]}",
    )
    study = mc.make_study(_scenario(text), samples=6, compare=["controller.K_r=100"])
    mc.run_serial(study, str(tmp_path))
    rows = _rows(tmp_path)
    failed = rows[rows["status"] == "failed"]
    assert len(rows) == 12 and 0 < len(failed) < 12
    assert failed["error"].str.contains("robots.mass").all()
    assert failed["max_sync_error"].isna().all()
    summary, markdown = mc.write_summary(str(tmp_path))
    for variant, mine in failed.groupby("variant"):
        assert summary["variants"][variant]["failed"] == len(mine) > 0
    assert (tmp_path / "summary.json").exists() and "failed" in markdown
    # The summary of the files (read with pyarrow) is that of the rows as
    # pandas reads them, NaN and nulls of the failed rows included.
    assert json.dumps(summary, sort_keys=True) == json.dumps(
        mc.summarize(mc.read_results(str(tmp_path))), sort_keys=True
    )


def test_summary_statistics_and_paired_differences():
    rng = np.random.default_rng(0)
    base = rng.normal(1.0, 0.1, 50)
    frame = pd.DataFrame(
        {
            "variant": ["baseline"] * 50 + ["v"] * 50,
            "sample": list(range(50)) * 2,
            "status": "ok",
            "converged": True,
            **{m: np.concatenate([base, base + 0.5]) for m in mc.METRICS},
        }
    )
    summary = mc.summarize(frame)
    stats = summary["variants"]["baseline"]["metrics"]["max_sync_error"]
    assert stats["mean"] == pytest.approx(np.mean(base))
    half = 1.96 * np.std(base, ddof=1) / np.sqrt(50)
    assert stats["ci95"] == pytest.approx([np.mean(base) - half, np.mean(base) + half])
    diff = summary["paired_differences"]["v"]["max_sync_error"]
    assert diff["mean"] == pytest.approx(0.5) and diff["std"] == pytest.approx(
        0.0, abs=1e-12
    )


def test_bad_study_input_is_one_line(tmp_path, capsys):
    from drake_formation import cli

    for argv, message in [
        (
            ["paper_study", "--samples", "0", "--output-dir", str(tmp_path / "a")],
            "--samples must be >= 1",
        ),
        (
            ["paper_study", "--samples", "2", "--output-dir", "/no/such/dir/x"],
            "/no/such/dir",
        ),
        (
            [
                "paper_study",
                "--samples",
                "2",
                "--output-dir",
                str(tmp_path / "b"),
                "--compare",
                "controller.betta=0",
            ],
            "controller.betta",
        ),
        (
            [
                "paper_study",
                "--samples",
                "2",
                "--output-dir",
                str(tmp_path / "c"),
                "--scheduler",
                "tcp://127.0.0.1:1",
            ],
            "--scheduler",
        ),
        (
            [
                "paper_study",
                "--samples",
                "2",
                "--output-dir",
                str(tmp_path / "d"),
                "--batch",
                "0",
            ],
            "--batch must be >= 1, got 0",
        ),
    ]:
        code = cli.main(["montecarlo", *argv])
        err = capsys.readouterr().err
        assert code == 2, argv
        assert message in err and len(err.strip().splitlines()) == 1, err


def test_diverged_samples_and_extra_variants(tmp_path):
    study = mc.make_study(
        _scenario(), samples=2, variants={"unstable": ["controller.K_r=1e6"]}
    )
    assert list(study.variants) == ["baseline", "unstable"]
    mc.run_serial(study, str(tmp_path))
    rows = _rows(tmp_path)
    unstable = rows[rows["variant"] == "unstable"]
    assert (unstable["status"] == "diverged").all()
    assert unstable["error"].str.contains("runaway_position_error").all()
    assert not unstable["converged"].any()
    summary = mc.summarize(rows)
    assert summary["variants"]["unstable"]["diverged"] == 2
    assert summary["variants"]["baseline"]["diverged"] == 0
    with pytest.raises(mc.StudyError, match="used twice"):
        mc.make_study(_scenario(), samples=1, variants={"baseline": []})


def _numbers(folder):
    rows = _rows(folder)
    return rows[COMPARED + [c for c in rows.columns if c.startswith("drawn_")]]


def test_a_batched_study_gives_the_rows_of_one_sample_per_simulator(tmp_path):
    """6 paired samples, 4 side by side: every row as --batch 1 gives it."""
    study = mc.make_study(_scenario(), samples=6, compare=["controller.K_eps=0"])
    assert [len(jobs) for jobs in study.batches(4)] == [4, 4, 2, 2]
    assert [jobs[0]["variant"] for jobs in study.batches(4)] == [
        "baseline",
        "controller.K_eps=0",
    ] * 2
    mc.run_serial(study, str(tmp_path / "batched"), batch=4)
    mc.run_serial(study, str(tmp_path / "single"), batch=1)
    batched, single = _numbers(tmp_path / "batched"), _numbers(tmp_path / "single")
    assert len(batched) == 12 and (batched["status"] == "ok").all()
    pd.testing.assert_frame_equal(batched, single, check_exact=False, rtol=1e-9)


def test_a_batch_reports_its_progress_while_it_runs(tmp_path):
    # Before: a bar at 0 until the first batch ended, then a jump.
    study = mc.make_study(_scenario(), samples=4, compare=["controller.K_eps=0"])
    reports = []
    mc.run_serial(
        study,
        str(tmp_path),
        batch=4,
        on_progress=lambda done, total: reports.append((done, total)),
    )
    done = [value for value, _ in reports]
    assert {total for _, total in reports} == {8}
    assert any(0 < value < 4 and value != int(value) for value in done)
    assert done == sorted(done) and done[-1] == 8


def test_dask_progress_events_count_a_running_batchs_part():
    from drake_formation.montecarlo.runner import _Progress

    seen = []
    progress = _Progress(lambda done, total: seen.append((done, total)), 2, 10, [4, 4])
    progress.event((0.0, {"batch": 0, "fraction": 0.5}))
    progress.event((0.0, {"batch": 1, "fraction": 0.25}))
    progress.finished(0, 4)
    progress.event((0.0, {"batch": 1, "fraction": 1.5}))  # clipped to the batch
    assert seen == [(4.0, 10), (5.0, 10), (7.0, 10), (10.0, 10)]


def test_a_diverging_sample_leaves_the_rest_of_its_batch_unchanged(tmp_path):
    # A robot of a hundredth of its mass makes the 5-ms loop unstable.
    text = STUDY.replace(
        "mass_scale: !Uniform {min: 0.8, max: 1.2}",
        "mass_scale: !UniformDiscrete {values: [1.0, 1.0, 0.003]}",
    )
    study = mc.make_study(_scenario(text), samples=6)
    mc.run_serial(study, str(tmp_path / "batched"), batch=6)
    mc.run_serial(study, str(tmp_path / "single"), batch=1)
    batched, single = _numbers(tmp_path / "batched"), _numbers(tmp_path / "single")
    assert set(batched["status"]) == {"ok", "diverged"}
    pd.testing.assert_frame_equal(batched, single, check_exact=False, rtol=1e-9)


def test_a_diverged_copy_is_frozen_and_the_others_run_on():
    """The guard freezes a copy when the monitor stops it: its state holds
    (finite), the others move on."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    from drake_formation.build import build_diagram
    from drake_formation.run import simulate_batch

    text = STUDY.replace(
        "mass_scale: !Uniform {min: 0.8, max: 1.2}",
        "mass_scale: !UniformDiscrete {values: [1.0, 1.0, 0.003]}",
    )
    base = load_scenario(data=text, overrides=["duration=0.2"])
    seeds = [mc.sample_seed(base.random_seed, i) for i in range(6)]
    built = build_diagram(base, copies=6)
    context = built.diagram.CreateDefaultContext()
    built.uncertainty.set_sample_seeds(context, seeds)
    simulator = Simulator(built.diagram, context)
    ApplySimulatorConfig(base.simulator_config, simulator)
    plant = built.plants[0].GetMyContextFromRoot(context)
    states = []
    with np.errstate(all="ignore"):
        for t in (0.1, 0.2):
            simulator.AdvanceTo(t)
            x = plant.get_continuous_state_vector().CopyToVector()
            states.append(x.reshape(6, -1))
    times = built.guard.frozen_times(built.guard.GetMyContextFromRoot(context))
    frozen = np.isfinite(times)
    assert 0 < np.count_nonzero(frozen) < 6
    moved = np.abs(states[1] - states[0]).max(axis=1)
    assert np.all(moved[frozen] == 0.0) and np.all(moved[~frozen] > 0.0)
    assert np.isfinite(states[1]).all()
    samples = [mc.scenario_of_seed(base, seed)[0] for seed in seeds]
    results = simulate_batch(base, seeds, samples, record_scenarios=False)
    stopped = np.array([not result.complete for result in results])
    np.testing.assert_array_equal(stopped, frozen)
    for result, time_ in zip(results, times, strict=True):
        if not result.complete:  # frozen at the sample the monitor stopped it
            assert f"t = {time_:.6g} s" in result.stop_reason


def test_the_batch_monitor_leaves_check_times_to_the_guard_and_tests_the_end():
    """At a step's end on one of the guard's check times the monitor does
    not test (the guard does, next); the run's last state is tested."""
    from drake_formation.build import build_diagram
    from drake_formation.run import _Watch

    base = load_scenario(data=STUDY, overrides=["runaway_position_error=0.5"])
    built = build_diagram(base, copies=3)
    context = built.diagram.CreateDefaultContext()
    plant = built.plants[0].GetMyContextFromRoot(context)
    x = plant.get_continuous_state_vector().CopyToVector().reshape(3, -1, 6)
    x[1, 2, 0] += 10.0  # copy 1's robot 2, 10 m off
    plant.SetContinuousState(x.ravel())
    watch = _Watch(built, context, base.runaway_position_error)
    period = built.guard.period()
    context.SetTime(4 * period)
    watch(context)
    assert watch.stop_reasons == ["", "", ""]
    watch.finish(context)
    assert watch.stop_times == [None, 4 * period, None]
    assert "robot 2's position error" in watch.stop_reasons[1]
    context.SetTime(4.5 * period)  # not a check time: tested here
    again = _Watch(built, context, base.runaway_position_error)
    again(context)
    assert again.stop_times == [None, 4.5 * period, None]


def test_a_continuous_batch_gives_its_rows_to_the_integrators_accuracy(tmp_path):
    """Error control shares one step size across the batch (the smallest
    any copy needs), so rows agree to the integrator's accuracy, not bits."""
    text = STUDY.replace("duration: 0.3", "duration: 0.1")
    scenario = load_scenario(data=text, overrides=["controller.mode=continuous"])
    _assert_continuous_rows_agree(mc.make_study(scenario, samples=4), tmp_path)


def _assert_continuous_rows_agree(study, folder):
    mc.run_serial(study, str(folder / "batched"), batch=study.samples)
    mc.run_serial(study, str(folder / "single"), batch=1)
    batched, single = _rows(folder / "batched"), _rows(folder / "single")
    assert len(batched) == study.samples
    assert batched["status"].tolist() == single["status"].tolist()
    ok = batched["status"] == "ok"
    period = load_scenario(data=study.scenario).log_period
    for metric in mc.METRICS:
        # A settling time moves by whole log periods.
        atol = period if metric == "settling_time" else 1e-9
        np.testing.assert_allclose(
            batched[metric][ok], single[metric][ok], rtol=1e-4, atol=atol
        )
    return batched


def test_a_continuous_batch_freezes_its_runaways(tmp_path, capsys):
    """Robots that lose their actuators fall behind beyond a 3-cm bound:
    those samples stop (frozen), the rest agree with their own runs."""
    text = STUDY.replace("duration: 0.3", "duration: 0.1").replace(
        "actuator_gain: !Uniform {min: 0.9, max: 1.0}",
        "actuator_gain: !UniformDiscrete {values: [1.0, 1.0, 1.0, 0.0]}",
    )
    scenario = load_scenario(
        data=text,
        overrides=["controller.mode=continuous", "runaway_position_error=0.03"],
    )
    batched = _assert_continuous_rows_agree(
        mc.make_study(scenario, samples=4), tmp_path
    )
    assert set(batched["status"]) == {"ok", "diverged"}
    # Every copy stopping early is no failure of the batch either.
    everyone = mc.make_study(
        load_scenario(
            data=scenario_to_yaml(scenario),
            overrides=["runaway_position_error=1e-6"],
        ),
        samples=3,
    )
    mc.run_serial(everyone, str(tmp_path / "all"), batch=3)
    assert (_rows(tmp_path / "all")["status"] == "diverged").all()
    assert "failed" not in capsys.readouterr().err


def test_an_integrator_failure_in_a_batch_runs_it_sample_by_sample(capsys):
    """One stiff copy must not fail the others: the batch says so and
    every sample reports its own run."""
    scenario = load_scenario(
        data=STUDY,
        overrides=[
            "controller.mode=continuous",
            "duration=0.05",
            "robots.mass=1e-8",
            "controller.K_r=1e9",
        ],
    )
    (jobs,) = list(mc.make_study(scenario, samples=2).batches(2))
    rows = mc.run_batch(jobs)
    err = capsys.readouterr().err
    assert "a batch of 2 samples failed (RuntimeError: a batch of 2: t = " in err
    assert "the integrator failed" in err
    alone = [mc.run_sample(job) for job in jobs]
    assert [row["status"] for row in rows] == [row["status"] for row in alone]
    assert [row["error"] for row in rows] == [row["error"] for row in alone]


def test_a_scenario_that_cannot_be_batched_runs_sample_by_sample(tmp_path):
    scenario = _scenario()
    study = mc.make_study(scenario, samples=2, build="per_robot")
    assert mc.batch_problem(
        load_scenario(data=study.scenario, overrides=["build=per_robot"])
    )
    assert mc.choose_batch(study, 2, 1) == 1
    rows = mc.run_batch(list(study.jobs()))
    assert [row["status"] for row in rows] == ["ok", "ok"]
    assert mc.choose_batch(mc.make_study(scenario, samples=40), 40, 2) == 20


def test_dask_still_has_the_private_flag_that_skips_its_forkserver_preload():
    from drake_formation.montecarlo import workarounds

    assert workarounds.skip_forkserver_preload()


def test_asyncio_does_not_report_the_gathers_a_ctrl_c_left_behind():
    """A Ctrl-C during a study leaves Dask's gather task to end in
    AllExit; asyncio logs it when the task is collected. The filter drops
    those records, and only those."""
    import logging

    from distributed.client import AllExit

    from drake_formation.montecarlo import workarounds

    workarounds.quiet_interrupted_gathers()
    workarounds.quiet_interrupted_gathers()  # once
    logger = logging.getLogger("asyncio")
    assert logger.filters.count(workarounds._interrupted_gather) == 1

    def record(error):
        return logging.LogRecord(
            "asyncio",
            logging.ERROR,
            __file__,
            1,
            "Task exception was never retrieved",
            None,
            (type(error), error, None),
        )

    assert not logger.filter(record(AllExit()))
    assert logger.filter(record(RuntimeError("a real one")))


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_a_batch_process_keeps_its_freed_memory_on_glibc():
    # Both settings taken (an mmap threshold above glibc's cap falls back
    # to the cap).
    assert mc.keep_freed_memory()
    assert mc.keep_freed_memory()


def test_the_default_batch_gives_each_worker_one_batch_of_a_variant():
    scenario = _scenario()
    paired = mc.make_study(scenario, samples=40, compare=["controller.beta=0"])
    # Two variants on two workers: a batch of each, not two of each.
    assert mc.choose_batch(paired, 80, 2) == 40
    # ... on four: two of each, of nearly equal size.
    assert mc.choose_batch(paired, 80, 4) == 20
    assert mc.choose_batch(mc.make_study(scenario, samples=7), 7, 2) == 4
    big = mc.make_study(
        scenario, samples=10 * mc.MAX_BATCH, compare=["controller.K_r=10"]
    )
    assert mc.choose_batch(big, 20 * mc.MAX_BATCH, 2) == mc.MAX_BATCH


def test_a_study_that_draws_nothing_needs_allow_identical(tmp_path, capsys):
    from drake_formation import cli

    argv = [
        "montecarlo",
        "paper_sync",
        "--set",
        "duration=0.02",
        "--set",
        "robots.count=4",
        "--set",
        "robots.mass=1.0",
    ]
    argv += ["--samples", "2", "--serial", "--quiet", "--batch", "1"]
    code = cli.main([*argv, "--output-dir", str(tmp_path / "a")])
    err = capsys.readouterr().err
    assert code == 2 and "every sample would be the same run" in err
    assert len(err.strip().splitlines()) == 1
    code = cli.main([*argv, "--output-dir", str(tmp_path / "b"), "--allow-identical"])
    capsys.readouterr()
    assert code == 0
    rows = _rows(tmp_path / "b")
    assert rows["max_position_error"].nunique() == 1


def test_a_study_in_which_every_sample_failed_exits_1(tmp_path, capsys):
    from drake_formation import cli

    study = tmp_path / "zero.yaml"
    study.write_text(
        STUDY.replace(
            "!Uniform {min: 0.8, max: 1.2}", "!UniformDiscrete {values: [0.0]}"
        )
    )
    out = str(tmp_path / "out")
    code = cli.main(
        ["montecarlo", str(study), "--samples", "2", "--serial", "--output-dir", out]
    )
    err = capsys.readouterr().err
    assert code == 1 and "every sample failed" in err
    assert (tmp_path / "out" / "plots").is_dir()  # as it says: no figures


def test_a_batch_that_raises_says_so_and_runs_its_samples_one_by_one(
    capsys, monkeypatch
):
    import drake_formation.run as run

    def broken(*args, **kwargs):
        raise RuntimeError("a bug in the batch")

    monkeypatch.setattr(run, "simulate_batch_metrics", broken)
    study = mc.make_study(_scenario(), samples=2)
    (jobs,) = list(study.batches(2))
    rows = mc.run_batch(jobs)
    err = capsys.readouterr().err
    assert "a batch of 2 samples failed (RuntimeError: a bug in the batch)" in err
    assert len(err.strip().splitlines()) == 1
    assert [row["status"] for row in rows] == ["ok", "ok"]  # one by one


def test_resuming_a_finished_study_starts_no_cluster(tmp_path, capsys, monkeypatch):
    from drake_formation import cli

    study = tmp_path / "small.yaml"
    study.write_text(STUDY)
    argv = ["montecarlo", str(study), "--samples", "2", "--quiet"]
    out = ["--output-dir", str(tmp_path / "out")]
    assert cli.main([*argv, *out, "--serial"]) == 0
    capsys.readouterr()
    rows = _rows(tmp_path / "out")

    def no_cluster(**kwargs):
        raise AssertionError("a cluster for a study with nothing left to run")

    monkeypatch.setattr(mc, "dask_client", no_cluster)
    monkeypatch.setattr(mc, "start_worker_server", no_cluster)
    (tmp_path / "out" / "summary.md").unlink()
    assert cli.main([*argv, *out, "--workers", "2", "--resume"]) == 0
    captured = capsys.readouterr()
    assert "nothing to run" in captured.err and "--batch" not in captured.err
    pd.testing.assert_frame_equal(_rows(tmp_path / "out"), rows)
    assert "no runs: the 2 runs were there before" in captured.out
    assert (tmp_path / "out" / "summary.md").exists()
    run = json.loads((tmp_path / "out" / "summary.json").read_text())["run"]
    assert run["rows"] == 0 and run["rows_before"] == 2
    assert run["samples_per_second"] is None
    # The folder of another study is refused before any cluster starts.
    other = ["--band", "0.002", "--workers", "2", "--resume"]
    assert cli.main([*argv, *other, *out]) == 2
    assert "differ from those of the study" in capsys.readouterr().err


def test_a_resumed_study_decides_serial_and_batch_on_its_pending_runs(
    tmp_path, capsys, monkeypatch
):
    from drake_formation import cli

    study_file = tmp_path / "small.yaml"
    study_file.write_text(STUDY)
    out = ["--output-dir", str(tmp_path / "out"), "--quiet"]
    argv = ["montecarlo", str(study_file), *out]
    assert cli.main([*argv, "--samples", "4", "--serial"]) == 0
    capsys.readouterr()
    # A break-even between the estimates of the 2 pending and the 6 asked.
    study = mc.make_study(_scenario(), samples=6)
    pending, asked = (mc.serial_estimate(study, n, 2) for n in (2, 6))
    monkeypatch.setattr(mc, "SERIAL_BREAK_EVEN", (pending + asked) / 2)

    def no_cluster(**kwargs):
        raise AssertionError("a cluster for 2 runs below the break-even")

    monkeypatch.setattr(mc, "dask_client", no_cluster)
    monkeypatch.setattr(mc, "start_worker_server", no_cluster)
    assert cli.main([*argv, "--samples", "6", "--resume"]) == 0
    captured = capsys.readouterr()
    assert "running in this process: 2 runs" in captured.err
    assert "--batch 2: 2 sample(s) per Simulator, for 2 runs" in captured.err
    assert sorted(_rows(tmp_path / "out")["sample"]) == list(range(6))
    assert "2 runs in" in captured.out and "4 runs were there before" in captured.out


def test_resuming_with_fewer_samples_runs_what_is_pending_on_the_cluster_asked(
    tmp_path, capsys, monkeypatch
):
    from drake_formation import cli

    study = tmp_path / "small.yaml"
    study.write_text(STUDY)
    out = ["--output-dir", str(tmp_path / "out"), "--quiet", "--batch", "1"]
    argv = ["montecarlo", str(study), *out]
    assert cli.main([*argv, "--samples", "4", "--serial"]) == 0
    rows = _rows(tmp_path / "out")
    # Sample 2's row lost; the folder still holds 3 rows, as many as
    # --samples 3 asks for, but not the same ones.
    (tmp_path / "out" / "results" / "baseline-0000002.parquet").unlink()
    asked = []
    real = mc.dask_client

    def recorded(**kwargs):
        asked.append(kwargs)
        return real(**kwargs)

    monkeypatch.setattr(mc, "dask_client", recorded)
    assert cli.main([*argv, "--samples", "3", "--resume", "--workers", "1"]) == 0
    capsys.readouterr()
    assert asked == [{"workers": 1, "scheduler": None}]
    again = _rows(tmp_path / "out")
    pd.testing.assert_frame_equal(again[COMPARED], rows[COMPARED])
