"""Speed of the two builds against a plain NumPy loop of the same law.

Usage: python benchmarks/run.py [--sections sampled continuous]
       [--sizes 20 100 1000 10000] [--duration 10] [--per-robot-max 100]
       [--continuous-duration 0.01] [--sync-duration 1] [--evaluations 2000]
       [--mc-samples 200 10000] [--mc-batches 50 100 200 400]
       [--mc-single-samples 20]
       [--repeat 1] [--mc-repeat 1] [--row-timeout 1800]
       [--output benchmarks/RESULTS.md]
       [--quick]

Prints, and writes as Markdown to ``--output`` (atomically, after every row
and at the end, so an interrupted run keeps what it measured), the targets
of the issue "Fast runs" beside the measured values, then every row. The
default file is benchmarks/RESULTS.md when every section runs, else
benchmarks/results-SECTIONS.md (e.g. results-montecarlo.md), so that a
partial run does not replace the other sections' rows.

sampled: for the bundled paper_sync scenario and for n robots on the same
law (the paper's gains, 5 ms sampling, ``--duration`` simulated), the wall
time of ``simulate`` in each build (checks, build, integration and the
Result), the real-time factor, the cost per robot per control step, and the
ratio to a plain NumPy loop that a user would otherwise write: the same law
functions, the formation evaluated every step, and the point mass integrated
exactly under the held force, with no Drake. The loop must land where the
Drake run does (the final-position gap is reported).

continuous: paper_sync in continuous mode (error-controlled integration):
7 robots with RK3 at accuracy 1e-9 for ``--continuous-duration`` (wall time
of ``simulate``, and its own integrator's steps, smallest step and error
control shrinkages); the time of one ``EvalTimeDerivatives`` of the
7-robot closed loop (at distinct times and states, so that no cache hides
the cost); the 20-robot paper_sync with RK5 at accuracy 1e-8 for
``--sync-duration``, against the NumPy zero-order-hold loop of
``--duration`` timed beside it.

Each row runs in a fresh Python process (this script with ``--row``), so
that none inherits another's memory or caches; its peak resident memory is
that process's (imports included, about 80 MiB). Each figure is the best of
``--repeat`` runs, but a Monte Carlo study's wall time: the median of
``--mc-repeat`` studies in a row. ``--quick`` is a smoke run (short
durations, small sizes, no file written unless ``--output`` is given) to
check that the script works; its figures mean nothing.
"""

import argparse
import dataclasses
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import time
import traceback

import numpy as np

PAPER_N = 20  # robots in paper_sync
CONTINUOUS_N = 7  # robots in the continuous rows of the issue
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "RESULTS.md")
ROW_PREFIX = "BENCHMARK_ROW "

# What the issue "Fast runs" asks, and the settings it asks it at.
FULL = dict(duration=10.0, continuous_duration=0.01, sync_duration=1.0)
QUICK = dict(
    mc_samples=[4],
    mc_batches=[2],
    mc_single_samples=2,
    sizes=[20, 40],
    duration=0.2,
    continuous_duration=0.001,
    sync_duration=0.001,
    evaluations=50,
    row_timeout=300.0,
)


# ---------------------------------------------------------------------------
# Scenarios and the plain NumPy loop


def phases_deg(n):
    """n angles, deg: each quadrant's share kept within 5..85 deg of it
    (evenly spaced angles would put robots a fraction of a degree from the
    axes, where the rounded rectangle moves them very fast, or, for counts
    that are not multiples of 4, on an axis, which inverse_shape refuses)."""
    phases = []
    for q in range(4):
        count = n // 4 + (q < n % 4)
        phases += [90 * q + 5 + 80 * (j + 0.5) / count for j in range(count)]
    return phases


def paper_overrides(n, duration, build):
    """Overrides of paper_sync for n robots (unit masses unless n = 20)."""
    overrides = [f"duration={duration}", f"build={build}"]
    if n != PAPER_N:
        overrides += [
            f"robots.count={n}",
            "robots.mass=1.0",
            f"formation.phase_deg={phases_deg(n)}",
        ]
    return overrides


def continuous_overrides(scheme, accuracy, duration):
    """Overrides for continuous mode with error-controlled ``scheme``."""
    overrides = [
        "controller.mode=continuous",
        f"simulator_config.integration_scheme={scheme}",
        f"simulator_config.accuracy={accuracy}",
    ]
    if duration < 0.005:
        # Only for --quick: the scenario wants period and log_period <=
        # duration (the period is unused in continuous mode).
        overrides += [f"controller.period={duration}", f"log_period={duration}"]
    return overrides


def scenario_for(n, duration, build, extra=()):
    """paper_sync with n robots (unit masses beyond the paper's 20)."""
    from drake_formation.scenario import load_scenario

    overrides = paper_overrides(n, duration, build) + list(extra)
    return load_scenario(name="paper_sync", overrides=overrides)


def numpy_loop(scenario):
    """The same sampled closed loop in plain NumPy: returns final positions."""
    from drake_formation.model import law
    from drake_formation.model.formation import make_formation

    ctrl = scenario.controller
    n, h = scenario.robots.count, ctrl.period
    formation = make_formation(scenario.formation, scenario.robots.count)
    mass = np.repeat(scenario.masses()[:, None], 2, axis=1)
    graph = scenario.graph()
    ref = formation.reference(0.0)
    q, v = ref.q_desired.copy(), np.zeros((n, 2))
    w = np.zeros((n, 2))
    steps = round(scenario.duration / h)
    for k in range(steps):
        ref = formation.reference(k * h)
        terms = law.fleet_synchronous_control(
            e=ref.q_desired - q,
            e_dot=ref.v_desired - v,
            v_desired=ref.v_desired,
            a_desired=ref.a_desired,
            v=v,
            c=ref.c,
            c_dot=ref.c_dot,
            c_ddot=ref.c_ddot,
            w=w,
            mass_estimate=mass,
            active=np.ones(n),
            graph=graph,
            beta=ctrl.beta,
            Lambda=ctrl.Lambda,
            K_eps=ctrl.K_eps,
            K_r=scenario.K_r_values(),
            adaptation_gain=0.0,
        )
        a = terms.force / mass
        q = q + h * v + 0.5 * h * h * a
        v = v + h * a
        w = w + h * terms.integral_rate
    return q


def best_of(repeat, function):
    """(shortest wall time of ``repeat`` calls, that call's value)."""
    best = None
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        wall = time.perf_counter() - start
        if best is None or wall < best[0]:
            best = (wall, value)
    return best


# ---------------------------------------------------------------------------
# One row, in its own process


def _peak_rss_mib():
    # ru_maxrss is in KiB on Linux, in bytes on macOS.
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (2**20 if sys.platform == "darwin" else 2**10)


# What simulate calls besides the integration, timed apart.
PHASES = ("check_scenario", "build_diagram", "analyze")


def _simulate_counting(scenario, progress):
    """Runs ``simulate`` and returns its Result with the statistics of the
    Simulator it made and the time spent in each of PHASES (the module's
    Simulator and those functions are wrapped for the call)."""
    import drake_formation.run as run_module
    from drake_formation import cache

    made, phases = [], {}
    originals = {
        name: getattr(run_module, name)
        for name in ("Simulator", *PHASES)
        if hasattr(run_module, name)
    }

    def recording(*args, **kwargs):
        simulator = originals["Simulator"](*args, **kwargs)
        made.append(simulator)
        return simulator

    def timed(name, function):
        def call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                phases[name] = phases.get(name, 0.0) + time.perf_counter() - start

        return call

    run_module.Simulator = recording
    for name in PHASES:
        if name in originals:
            setattr(run_module, name, timed(name, originals[name]))
    # simulate builds through the diagram cache (cold in a row's process).
    diagram_for = cache.diagram_for
    cache.diagram_for = timed("build_diagram", diagram_for)
    try:
        result = run_module.simulate(scenario, progress=progress)
    finally:
        for name, function in originals.items():
            setattr(run_module, name, function)
        cache.diagram_for = diagram_for
    integrator = made[-1].get_integrator()
    stats = dict(
        phases=phases,
        steps=integrator.get_num_steps_taken(),
        smallest_step=integrator.get_smallest_adapted_step_size_taken(),
        largest_step=integrator.get_largest_step_size_taken(),
        shrinkages=integrator.get_num_step_shrinkages_from_error_control(),
        derivative_evaluations=integrator.get_num_derivative_evaluations(),
    )
    return result, stats


def _progress_printer(label):
    """A progress callback for ``simulate`` that prints at most every 15 s."""
    start = time.perf_counter()
    last = [start]

    def progress(t):
        now = time.perf_counter()
        if now - last[0] >= 15.0:
            last[0] = now
            print(
                f"    {label}: {t:.4g} s simulated after {now - start:.0f} s",
                file=sys.stderr,
                flush=True,
            )

    return progress


def _row_simulate(spec):
    scenario = scenario_for(spec["n"], spec["duration"], spec["build"], spec["extra"])
    progress = _progress_printer(spec["label"])
    wall, (result, stats) = best_of(
        spec["repeat"], lambda: _simulate_counting(scenario, progress)
    )
    out = dict(wall=wall, complete=result.complete, stop_reason=result.stop_reason)
    out.update(stats)
    if spec.get("final"):
        out["q_final"] = result.q[-1].tolist()
    return out


def _row_numpy(spec):
    scenario = scenario_for(spec["n"], spec["duration"], "fleet")
    wall, q = best_of(spec["repeat"], lambda: numpy_loop(scenario))
    return dict(wall=wall, complete=True, q_final=q.tolist())


def _row_derivative(spec):
    """ms per EvalTimeDerivatives of the closed loop at (t, x) as simulate
    starts it, each call at a new time and state (so that no cache entry of
    the previous call is valid)."""
    from drake_formation.build import build_diagram

    scenario = scenario_for(spec["n"], spec["duration"], spec["build"], spec["extra"])
    diagram = build_diagram(scenario).diagram
    context = diagram.CreateDefaultContext()  # the scenario's start
    x0 = context.get_continuous_state_vector().CopyToVector()
    count = spec["evaluations"]
    times = np.linspace(0.0, scenario.duration, count + 10)
    # Distinct states near the start (each entry within 1e-6 of it), as an
    # integrator's stages see them.
    offsets = 1e-6 * np.sin(np.arange(count + 10)[:, None] + np.arange(len(x0)))
    for k in range(10):  # warm up
        context.SetTime(times[k])
        context.SetContinuousState(x0 + offsets[k])
        diagram.EvalTimeDerivatives(context)

    def evaluate():
        for k in range(10, count + 10):
            context.SetTime(times[k])
            context.SetContinuousState(x0 + offsets[k])
            diagram.EvalTimeDerivatives(context)

    wall, _ = best_of(spec["repeat"], evaluate)
    # The cost of setting the time and state alone, for reference.
    start = time.perf_counter()
    for k in range(10, count + 10):
        context.SetTime(times[k])
        context.SetContinuousState(x0 + offsets[k])
    setting = time.perf_counter() - start
    return dict(
        wall=wall,
        complete=True,
        evaluations=count,
        ms_per_evaluation=1e3 * wall / count,
        ms_setting=1e3 * setting / count,
    )


def _row_montecarlo(spec):
    """A study of the bundled paper_study through the command line, timed
    from outside (wall) and inside (its summary's run record), ``studies``
    times in a row (``--mc-repeat``): the median wall time (the lower of
    the middle two for an even K; the machine's speed varies, and a
    wall-time target is about the usual run, not the best one), the range,
    and the run record of the median run."""
    runs = sorted(
        (_study_once(spec) for _ in range(spec.get("studies", 1))),
        key=lambda r: r["wall"],
    )
    median = runs[(len(runs) - 1) // 2]
    return dict(
        median,
        walls=[r["wall"] for r in runs],
        complete=True,
        children_rss_mib=max(r["rss_mib"] for r in runs),
    )


def _study_once(spec):
    import tempfile

    with tempfile.TemporaryDirectory(prefix="benchmark-study-") as folder:
        command = [
            sys.executable,
            "-m",
            "drake_formation.cli",
            "montecarlo",
            "paper_study",
            "--samples",
            str(spec["samples"]),
            "--compare",
            "controller.beta=0",
            "controller.K_eps=0",
            "--output-dir",
            os.path.join(folder, "study"),
            "--workers",
            str(spec["workers"]),
            "--quiet",
            *(["--batch", str(spec["batch"])] if spec.get("batch") else []),
        ]
        start = time.perf_counter()
        with tempfile.TemporaryFile("w+") as err:
            process = subprocess.Popen(
                command, stdout=subprocess.DEVNULL, stderr=err, text=True
            )
            rss = _largest_rss_until_exit(process)
            wall = time.perf_counter() - start
            if process.returncode != 0:
                err.seek(0)
                raise RuntimeError(err.read().strip().splitlines()[-1][:300])
        with open(os.path.join(folder, "study", "summary.json")) as f:
            run = json.load(f)["run"]
    return dict(wall=wall, run=run, rss_mib=rss)


def _largest_rss_until_exit(process, interval=0.1) -> float:
    """Waits for ``process`` and returns the largest resident memory (MiB)
    that it or a descendant held, sampled every ``interval`` s. Sampled, not
    getrusage's RUSAGE_CHILDREN: the cluster's workers are the children of
    its worker server, which outlives the command and is never waited for,
    so their peaks never reach this process."""
    import psutil

    root = psutil.Process(process.pid)
    largest = 0
    while process.poll() is None:
        try:
            tree = [root, *root.children(recursive=True)]
        except psutil.Error:
            tree = []
        for member in tree:
            try:
                largest = max(largest, member.memory_info().rss)
            except psutil.Error:
                pass
        time.sleep(interval)
    return largest / 2**20


def _row_batch(spec):
    """One batch of ``batch`` paper_study samples through
    ``montecarlo.run_batch``, twice in this process: the first builds the
    diagram, the second reuses it (as a study's worker does)."""
    from drake_formation import montecarlo
    from drake_formation.scenario import load_scenario

    study = montecarlo.make_study(
        load_scenario(name="paper_study"), samples=spec["batch"]
    )
    jobs = list(study.jobs())
    times = []
    for _ in range(2):
        start = time.perf_counter()
        rows = montecarlo.run_batch(jobs)
        times.append(time.perf_counter() - start)
        if any(row["status"] != "ok" for row in rows):
            raise RuntimeError(next(r["error"] for r in rows if r["status"] != "ok"))
    return dict(wall=times[1], first=times[0], complete=True)


ROW_KINDS = {
    "batch": _row_batch,
    "simulate": _row_simulate,
    "numpy": _row_numpy,
    "derivative": _row_derivative,
    "montecarlo": _row_montecarlo,
}


def run_row_here(spec):
    """Runs one row in this process; prints its JSON result on stdout."""
    imported = None
    try:
        import drake_formation.build
        import drake_formation.run  # noqa: F401

        imported = _peak_rss_mib()
        out = ROW_KINDS[spec["kind"]](spec)
        out["error"] = ""
    except Exception as error:  # reported in the table, not a crash
        traceback.print_exc()
        where = traceback.extract_tb(error.__traceback__)[-1]
        out = dict(
            complete=False,
            error=f"{type(error).__name__}: {error} "
            f"({os.path.basename(where.filename)}:{where.lineno})",
        )
    out["peak_rss_mib"] = _peak_rss_mib()
    if imported is not None:
        out["imported_rss_mib"] = imported
    print(ROW_PREFIX + json.dumps(out), flush=True)
    return 0 if not out["error"] else 1


def run_row(spec, timeout):
    """Runs one row in a fresh process and returns its result dict."""
    command = [sys.executable, os.path.abspath(__file__), "--row", json.dumps(spec)]
    try:
        done = subprocess.run(
            command,
            stdout=subprocess.PIPE,
            text=True,
            timeout=timeout or None,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return dict(complete=False, error=f"timed out after {timeout:g} s")
    for line in reversed(done.stdout.splitlines()):
        if line.startswith(ROW_PREFIX):
            return json.loads(line[len(ROW_PREFIX) :])
    if done.returncode < 0:
        reason = f"killed by signal {-done.returncode}"
        if done.returncode == -9:
            reason += " (out of memory?)"
    else:
        reason = f"exited with status {done.returncode} and no result"
    return dict(complete=False, error=reason)


# ---------------------------------------------------------------------------
# The plan: which rows, with which settings


@dataclasses.dataclass
class Row:
    key: tuple
    label: str
    spec: dict
    result: dict | None = None


def size_label(n):
    return "paper_sync" if n == PAPER_N else f"{n:,} robots"


def plan(args):
    rows = []

    def add(key, label, **spec):
        spec.setdefault("extra", [])
        rows.append(Row(key, label, dict(spec, label=label, repeat=args.repeat)))

    if "sampled" in args.sections:
        for n in args.sizes:
            label = size_label(n)
            add(
                ("sampled", n, "numpy"),
                f"{label} numpy loop",
                kind="numpy",
                n=n,
                duration=args.duration,
            )
            for build in ("per_robot", "fleet"):
                if build == "per_robot" and n > args.per_robot_max:
                    continue
                add(
                    ("sampled", n, build),
                    f"{label} {build}",
                    kind="simulate",
                    n=n,
                    duration=args.duration,
                    build=build,
                    final=True,
                )
    if "montecarlo" in args.sections:
        for samples in args.mc_samples:
            add(
                ("montecarlo", samples),
                f"paper_study {samples} paired samples, default batch",
                kind="montecarlo",
                samples=samples,
                workers=2,
                studies=args.mc_repeat,
            )
        for batch in args.mc_batches:
            add(
                ("batch", batch),
                f"paper_study, one batch of {batch}",
                kind="batch",
                batch=batch,
            )
        add(
            ("montecarlo", "single"),
            f"paper_study {args.mc_single_samples} paired samples, --batch 1",
            kind="montecarlo",
            samples=args.mc_single_samples,
            workers=2,
            batch=1,
        )
    if "continuous" in args.sections:
        rk3 = continuous_overrides("runge_kutta3", 1e-9, args.continuous_duration)
        for build in ("fleet", "per_robot"):
            add(
                ("rk3", build),
                f"continuous {CONTINUOUS_N} robots RK3 {build}",
                kind="simulate",
                n=CONTINUOUS_N,
                duration=args.continuous_duration,
                build=build,
                extra=rk3,
            )
        for build in ("fleet", "per_robot"):
            add(
                ("derivative", build),
                f"derivative {CONTINUOUS_N} robots {build}",
                kind="derivative",
                n=CONTINUOUS_N,
                duration=args.continuous_duration,
                build=build,
                extra=rk3,
                evaluations=args.evaluations,
            )
        add(
            ("rk5", "numpy"),
            f"paper_sync numpy loop {args.duration:g} s",
            kind="numpy",
            n=PAPER_N,
            duration=args.duration,
        )
        rk5 = continuous_overrides("runge_kutta5", 1e-8, args.sync_duration)
        for build in ("fleet", "per_robot"):
            add(
                ("rk5", build),
                f"continuous paper_sync RK5 {build}",
                kind="simulate",
                n=PAPER_N,
                duration=args.sync_duration,
                build=build,
                extra=rk5,
            )
    return rows


# ---------------------------------------------------------------------------
# Tables


def _fmt(value, spec):
    return "" if value is None else format(value, spec)


def _table_head(header):
    return ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]


def _table_line(header, cells, note=None):
    """A Markdown row of ``cells``, then ``note`` if given, padded to header."""
    cells = [str(c) for c in cells] + ([note] if note is not None else [])
    cells += [""] * (len(header) - len(cells))
    return "| " + " | ".join(cells) + " |"


def _phases(result):
    """'check / build / Result' seconds of a simulate row (see PHASES)."""
    phases = result.get("phases")
    if phases is None:
        return ""
    return " / ".join(
        f"{phases[name]:.2f}" if name in phases else "?" for name in PHASES
    )


def _failure(result):
    """Why a row has no figure, or '' if it has one."""
    if result is None:
        return "not run yet"
    if result.get("error"):
        return "failed: " + _one_cell(result["error"])
    if not result.get("complete", True):
        return "stopped early: " + _one_cell(result["stop_reason"])
    return ""


def _one_cell(text):
    """``text`` on one line, short, with no '|' to break a table."""
    return " ".join(text.split())[:200].replace("|", "/")


class Tables:
    """Renders the measured rows as Markdown."""

    def __init__(self, args, rows):
        self.args, self.rows = args, rows
        self.by_key = {row.key: row for row in rows}
        # Whether the settings are the (else targets are not checked).
        self.full = all(getattr(args, k) == v for k, v in FULL.items())

    def result(self, key):
        row = self.by_key.get(key)
        return None if row is None else row.result

    def ok(self, key):
        result = self.result(key)
        return result is not None and not _failure(result)

    def met(self, condition):
        if condition is None:
            return ""
        if not self.full:
            return "not checked (not the issue's durations)"
        return "yes" if condition else "**no**"

    def measured_or_why(self, key, text):
        if key not in self.by_key:
            return "not in this run"
        failure = _failure(self.result(key))
        return failure or text()

    # The table

    def targets(self):
        a = self.args
        lines = [
            "| run | target (quiet 2-core machine) | measured | met |",
            "| --- | --- | --- | --- |",
        ]

        def line(run, target, measured, met=""):
            lines.append(f"| {run} | {target} | {measured} | {met} |")

        key = ("sampled", PAPER_N, "per_robot")
        line(
            f"paper_sync, per_robot, {a.duration:g} s simulated",
            "<= 2.0 s",
            self.measured_or_why(key, lambda: f"{self.result(key)['wall']:.2f} s"),
            self.met(self.result(key)["wall"] <= 2.0) if self.ok(key) else "",
        )
        key, base = ("sampled", PAPER_N, "fleet"), ("sampled", PAPER_N, "numpy")
        ratio = None
        if self.ok(key) and self.ok(base):
            ratio = self.result(key)["wall"] / self.result(base)["wall"]
        line(
            f"paper_sync, fleet, {a.duration:g} s",
            "<= 0.6x the plain NumPy loop",
            self.measured_or_why(
                key,
                lambda: (
                    f"{self.result(key)['wall']:.2f} s"
                    + (
                        f" = {ratio:.2f}x the NumPy loop "
                        f"({self.result(base)['wall']:.2f} s)"
                        if ratio is not None
                        else ""
                    )
                ),
            ),
            self.met(ratio <= 0.6) if ratio is not None else "",
        )
        key = ("sampled", 1000, "fleet")
        cost = self._cost(key)
        line(
            f"1000 robots, fleet, {a.duration:g} s",
            "<= 1.5 us per robot-step",
            self.measured_or_why(
                key, lambda: f"{cost:.2f} us ({self.result(key)['wall']:.2f} s)"
            ),
            self.met(cost <= 1.5) if cost is not None else "",
        )
        key = ("sampled", 10000, "fleet")
        line(
            f"10,000 robots, fleet, {a.duration:g} s",
            "runs; time and peak memory",
            self.measured_or_why(
                key,
                lambda: (
                    f"{self.result(key)['wall']:.2f} s "
                    f"({self._cost(key):.2f} us per robot-step), "
                    f"peak {self.result(key)['peak_rss_mib']:.0f} MiB"
                ),
            ),
            self.met(True) if self.ok(key) else "",
        )
        line(
            f"continuous, {CONTINUOUS_N} robots, RK3 at accuracy 1e-9, "
            f"{a.continuous_duration:g} s simulated",
            "steps taken, smallest step, wall time",
            "; ".join(
                f"{build}: "
                + self.measured_or_why(
                    ("rk3", build),
                    lambda build=build: self._steps(("rk3", build)),
                )
                for build in ("fleet", "per_robot")
            ),
        )
        key = ("derivative", "fleet")
        ms = self.result(key)["ms_per_evaluation"] if self.ok(key) else None
        other = ("derivative", "per_robot")
        line(
            f"continuous derivative evaluation, {CONTINUOUS_N} robots (fleet)",
            "<= 0.15 ms",
            self.measured_or_why(key, lambda: f"{ms:.3f} ms")
            + (
                f" (per_robot: {self.result(other)['ms_per_evaluation']:.3f} ms)"
                if self.ok(other)
                else ""
            ),
            self.met(ms <= 0.15) if ms is not None else "",
        )
        fleet, per_robot, base = (
            ("rk5", "fleet"),
            ("rk5", "per_robot"),
            ("rk5", "numpy"),
        )
        ratio = None
        if self.ok(fleet) and self.ok(base):
            ratio = self.result(fleet)["wall"] / self.result(base)["wall"]
        measured = "fleet: " + self.measured_or_why(
            fleet,
            lambda: (
                f"{self.result(fleet)['wall']:.2f} s"
                + (
                    f" = {ratio:.2f}x the NumPy loop of {a.duration:g} s "
                    f"({self.result(base)['wall']:.2f} s)"
                    if ratio is not None
                    else ""
                )
            ),
        )
        measured += "; per_robot: " + self.measured_or_why(
            per_robot, lambda: f"{self.result(per_robot)['wall']:.2f} s"
        )
        met = None
        if ratio is not None and self.ok(per_robot):
            met = (
                self.result(fleet)["wall"] <= 10.0
                and ratio <= 9.0
                and self.result(per_robot)["wall"] <= 30.0
            )
        line(
            f"continuous paper_sync, {a.sync_duration:g} s, RK5 at accuracy 1e-8, "
            "fleet and per_robot",
            "fleet <= 10 s and <= 9x a plain NumPy zero-order-hold loop of 10 s "
            "timed beside it; per_robot <= 30 s",
            measured,
            self.met(met),
        )
        return lines

    def _cost(self, key):
        """us per robot per control step of a sampled row, or None."""
        if not self.ok(key):
            return None
        n, steps = key[1], round(self.args.duration / 0.005)
        return 1e6 * self.result(key)["wall"] / (n * steps)

    def _steps(self, key):
        r = self.result(key)
        return (
            f"{r['steps']} steps, smallest {r['smallest_step']:.2e} s, "
            f"{r['wall']:.2f} s"
        )

    # Every row

    def sampled(self):
        header = [
            "run",
            "robots",
            "build",
            "wall time (s)",
            "of which check / build / Result (s)",
            "real-time factor",
            "us per robot per step",
            "/ numpy loop",
            "final-position gap (m)",
            "peak RSS (MiB)",
        ]
        lines = _table_head(header)
        for n in self.args.sizes:
            base = self.result(("sampled", n, "numpy"))
            for build in ("per_robot", "fleet", "numpy"):
                key = ("sampled", n, build)
                cells = [size_label(n), n, "numpy loop" if build == "numpy" else build]
                if key not in self.by_key:
                    lines.append(
                        _table_line(header, cells, "not run (> --per-robot-max)")
                    )
                    continue
                r = self.result(key)
                failure = _failure(r)
                if failure:
                    lines.append(_table_line(header, cells, failure))
                    continue
                ratio = gap = None
                if base is not None and not _failure(base):
                    ratio = r["wall"] / base["wall"]
                    if build != "numpy":
                        gap = float(
                            np.max(np.abs(np.array(r["q_final"]) - base["q_final"]))
                        )
                cells += [
                    f"{r['wall']:.2f}",
                    _phases(r),
                    f"{self.args.duration / r['wall']:.1f}",
                    f"{self._cost(key):.2f}",
                    _fmt(ratio, ".2f"),
                    _fmt(gap, ".1e"),
                    f"{r['peak_rss_mib']:.0f}",
                ]
                lines.append(_table_line(header, cells))
        return lines

    def continuous(self):
        a = self.args
        header = [
            "run",
            "build",
            "simulated (s)",
            "wall time (s)",
            "of which check / build / Result (s)",
            "steps taken",
            "smallest step (s)",
            "largest step (s)",
            "error-control shrinkages",
            "derivative evaluations",
            "wall time / evaluations (ms)",
            "peak RSS (MiB)",
        ]
        lines = _table_head(header)
        runs = [
            (
                "rk3",
                f"{CONTINUOUS_N} robots, RK3, accuracy 1e-9",
                a.continuous_duration,
            ),
            ("rk5", "paper_sync, RK5, accuracy 1e-8", a.sync_duration),
        ]
        for section, title, simulated in runs:
            for build in ("fleet", "per_robot"):
                key = (section, build)
                if key not in self.by_key:
                    continue
                r = self.result(key)
                cells = [title, build, f"{simulated:g}"]
                failure = _failure(r)
                if failure:
                    lines.append(_table_line(header, cells, failure))
                    continue
                evaluations = r["derivative_evaluations"]
                per_evaluation = 1e3 * r["wall"] / evaluations if evaluations else None
                cells += [
                    f"{r['wall']:.2f}",
                    _phases(r),
                    r["steps"],
                    f"{r['smallest_step']:.2e}",
                    f"{r['largest_step']:.2e}",
                    r["shrinkages"],
                    evaluations,
                    _fmt(per_evaluation, ".3f"),
                    f"{r['peak_rss_mib']:.0f}",
                ]
                lines.append(_table_line(header, cells))
        key = ("rk5", "numpy")
        if key in self.by_key:
            r = self.result(key)
            cells = ["paper_sync, NumPy zero-order-hold loop", "numpy loop"]
            cells.append(f"{a.duration:g}")
            failure = _failure(r)
            if failure:
                lines.append(_table_line(header, cells, failure))
            else:
                cells += [f"{r['wall']:.2f}"] + [""] * 7 + [f"{r['peak_rss_mib']:.0f}"]
                lines.append(_table_line(header, cells))
        header = [
            "derivative evaluation",
            "build",
            "ms per evaluation",
            "of which setting time and state (ms)",
            "evaluations",
            "peak RSS (MiB)",
        ]
        lines += ["", *_table_head(header)]
        for build in ("fleet", "per_robot"):
            key = ("derivative", build)
            if key not in self.by_key:
                continue
            r = self.result(key)
            cells = [f"{CONTINUOUS_N} robots, continuous", build]
            failure = _failure(r)
            if failure:
                lines.append(_table_line(header, cells, failure))
                continue
            cells += [
                f"{r['ms_per_evaluation']:.3f}",
                f"{r['ms_setting']:.4f}",
                r["evaluations"],
                f"{r['peak_rss_mib']:.0f}",
            ]
            lines.append(_table_line(header, cells))
        return lines

    def text(self, command, machine, done):
        a = self.args
        measured = sum(row.result is not None for row in self.rows)
        parts = [
            f"`{command}`: {machine}.",
            f"Best of {a.repeat}; every row in a fresh process; peak RSS is "
            "that process's, imports included"
            + (
                f" ({self._imported():.0f} MiB before the row's work)."
                if self._imported() is not None
                else "."
            ),
        ]
        if a.quick:
            parts.append("**--quick: a smoke run; the figures mean nothing.**")
        if not done:
            parts.append(f"**Partial: {measured} of {len(self.rows)} rows measured.**")
        sections = ["\n".join(parts), '## Targets (issue "Fast runs")']
        sections.append("\n".join(self.targets()))
        if "sampled" in a.sections:
            sections += [
                "## Sampled",
                f"{a.duration:g} s simulated, 5 ms sampling; paper_sync, or "
                "paper_sync with n robots of unit mass at angles 5..85 deg "
                "into each quadrant. Wall time of `simulate` (checks, build, "
                "integration, Result; check / build / Result: the time in "
                "`check_scenario`, `build_diagram` and `analyze`, the rest "
                "is integration and logging); the NumPy loop is the same law "
                "without Drake; the gap is the largest final-position "
                "difference between the two (m).",
                "\n".join(self.sampled()),
            ]
        if "continuous" in a.sections:
            sections += [
                "## Continuous",
                "paper_sync with controller.mode=continuous and error "
                f"control; {CONTINUOUS_N} robots: paper_sync with "
                f"robots.count={CONTINUOUS_N}, unit masses, angles 5..85 deg "
                "into each quadrant (no bundled scenario has 7 robots). Wall "
                "time of `simulate` (split as in Sampled); steps and "
                "derivative evaluations from its own integrator, "
                "so wall time / evaluations bounds one evaluation's cost "
                "from above. Derivative evaluation: `EvalTimeDerivatives` of "
                f"the closed loop, {a.evaluations} calls, each at a new time "
                f"in [0, {a.continuous_duration:g}] s and a new state within "
                "1e-6 of the initial one (as simulate sets it), so that no "
                "cache hides the cost.",
                "\n".join(self.continuous()),
            ]
        if "montecarlo" in a.sections:
            sections += [
                "## Monte Carlo",
                "`drake-formation montecarlo paper_study --samples N --compare "
                "controller.beta=0 controller.K_eps=0 --workers 2` (N paired "
                "samples: 2 N runs of 10 s): wall time from outside (start, "
                "cluster, study, summary; with --mc-repeat K, the median of K "
                "studies in a row and their range), the study's own time and "
                "rate (summary.json, of the median study), the batch it "
                "chose, and the largest resident memory of its processes "
                "(Dask workers included). Target of "
                'the issue "Monte Carlo at scale": 200 paired samples in <= '
                "20 s; 10,000 in <= 15 min (`--mc-samples 10000`). Batched "
                "rows equal `--batch 1` rows: tests/test_montecarlo.py.",
                "\n".join(self.montecarlo()),
                "One batch of B paper_study samples (`montecarlo.run_batch`, "
                "one process): the first run builds its diagram, the second "
                "reuses it, as a study's worker does; per run: the second's "
                "time / B. The default batch's largest size "
                "(`montecarlo.MAX_BATCH`) is chosen from these.",
                "\n".join(self.batches()),
            ]
        return "\n\n".join(sections) + "\n"

    def montecarlo(self):
        header = [
            "run",
            "runs",
            "batch",
            "wall time (s)",
            "in the study (s)",
            "runs per second",
            "target",
            "met",
            "peak RSS (MiB)",
        ]
        lines = _table_head(header)
        targets = {200: 20.0, 10000: 900.0}
        for row in self.rows:
            if row.key[0] != "montecarlo":
                continue
            r, cells = row.result, [row.label]
            failure = _failure(r) if r is not None else "not run"
            if failure:
                lines.append(_table_line(header, cells, failure))
                continue
            run = r["run"]
            target = targets.get(row.key[1])
            walls = r.get("walls", [r["wall"]])
            wall = f"{r['wall']:.1f}"
            if len(walls) > 1:
                wall += f" ({walls[0]:.1f} to {walls[-1]:.1f}; median of {len(walls)})"
            cells += [
                run["rows"],
                run["batch"],
                wall,
                f"{run['wall_time_s']:.1f}",
                f"{run['samples_per_second']:.2f}",
                "" if target is None else f"<= {target:g} s",
                "" if target is None else ("yes" if r["wall"] <= target else "**no**"),
                f"{r['children_rss_mib']:.0f}",
            ]
            lines.append(_table_line(header, cells))
        return lines

    def batches(self):
        header = [
            "batch",
            "first (s)",
            "second (s)",
            "ms per run (second)",
            "peak RSS (MiB)",
        ]
        lines = _table_head(header)
        for row in self.rows:
            if row.key[0] != "batch":
                continue
            r, cells = row.result, [row.key[1]]
            failure = _failure(r) if r is not None else "not run"
            if failure:
                lines.append(_table_line(header, cells, failure))
                continue
            cells += [
                f"{r['first']:.2f}",
                f"{r['wall']:.2f}",
                f"{1e3 * r['wall'] / row.key[1]:.1f}",
                f"{r['peak_rss_mib']:.0f}",
            ]
            lines.append(_table_line(header, cells))
        return lines

    def _imported(self):
        values = [
            row.result["imported_rss_mib"]
            for row in self.rows
            if row.result and "imported_rss_mib" in row.result
        ]
        return max(values) if values else None


# ---------------------------------------------------------------------------
# Main


# The machine's speed moves between machines and hours (the plain NumPy loop
# of paper_sync took 2.3 s on an Intel machine, 0.90 s on the AMD EPYC one of
# 2026-12-18 and 1.6 to 1.7 s on one of 2026-12-22, where 3a11bcc's 200
# paired samples took 41 to 44 s against 15 to 20 s the day before): every
# run states its yardstick, so that figures of two runs can be compared.
def machine_speed(repeat=3):
    """Returns the shortest wall time (s) of ``repeat`` plain NumPy loops of
    paper_sync, 10 s (:func:`numpy_loop`), measured in this process."""
    scenario = scenario_for(20, 10.0, "fleet")
    return best_of(repeat, lambda: numpy_loop(scenario))[0]


def machine_line():
    processor = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    processor = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = f"load average {os.getloadavg()[0]:.2f} at start"
    except OSError:
        load = ""
    date = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    return (
        f"{date}; {processor}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, drake {_drake_version()}"
        + (f", {load}" if load else "")
        + f"; its plain NumPy loop of paper_sync, 10 s: {machine_speed():.2f} s "
        "(best of 3)"
    )


def _drake_version():
    from importlib.metadata import version

    return version("drake")


def write_atomically(path, text):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def parse(argv):
    parser = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Settings not given take the issue's values, or with --quick "
        "short ones.",
    )
    parser.add_argument(
        "--sections",
        nargs="+",
        choices=("sampled", "continuous", "montecarlo"),
        default=["sampled", "continuous", "montecarlo"],
    )
    parser.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        help="robot counts of the sampled rows (20 is paper_sync; others "
        "unit masses, angles 5..85 deg into each quadrant); default 20 100 "
        "1000 10000",
    )
    parser.add_argument("--duration", type=float, help="sampled rows, s; default 10")
    parser.add_argument(
        "--per-robot-max",
        type=int,
        default=100,
        help="largest n for the per-robot build (it is slow)",
    )
    parser.add_argument(
        "--continuous-duration",
        type=float,
        help=f"the {CONTINUOUS_N}-robot RK3 row, s; default 0.01",
    )
    parser.add_argument(
        "--sync-duration",
        type=float,
        help="the continuous paper_sync RK5 rows, s; default 1",
    )
    parser.add_argument(
        "--evaluations",
        type=int,
        help="derivative evaluations timed; default 2000",
    )
    parser.add_argument(
        "--mc-samples",
        type=int,
        nargs="+",
        help="paired samples of the batched Monte Carlo rows (each a baseline "
        "and a variant); default 200 (10000: the issue's large study, ~30 min)",
    )
    parser.add_argument(
        "--mc-batches",
        type=int,
        nargs="+",
        help="sizes of the one-batch rows (run_batch alone); default 50 100 200 400",
    )
    parser.add_argument(
        "--mc-single-samples",
        type=int,
        help="paired samples of the --batch 1 row; default 20",
    )
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument(
        "--mc-repeat",
        type=int,
        default=1,
        help="runs of each --mc-samples study in a row; its row gives the "
        "median wall time and the range",
    )
    parser.add_argument(
        "--row-timeout",
        type=float,
        help="s; a row running longer is stopped and reported (0: none); default 1800",
    )
    parser.add_argument(
        "--output",
        help=f"Markdown file; default {os.path.relpath(RESULTS)} with every section, "
        "benchmarks/results-SECTIONS.md with some (none with --quick)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run: short durations and small sizes",
    )
    parser.add_argument("--row", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    defaults = dict(
        sizes=[20, 100, 1000, 10000],
        mc_samples=[200],
        mc_batches=[50, 100, 200, 400],
        mc_single_samples=20,
        **FULL,
        evaluations=2000,
        row_timeout=1800.0,
    )
    if args.quick:
        defaults.update(QUICK)
    for name, value in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    if args.output is None and not args.quick:
        # Some sections only: their own file, so that RESULTS.md keeps the
        # rows of the others.
        everything = set(args.sections) == {"sampled", "continuous", "montecarlo"}
        args.output = RESULTS
        if not everything:
            stem = "-".join(sorted(set(args.sections)))
            args.output = os.path.join(os.path.dirname(RESULTS), f"results-{stem}.md")
    return parser, args


def main(argv=None):
    parser, args = parse(argv)
    if args.row is not None:
        return run_row_here(json.loads(args.row))
    if min(args.sizes) < 1:
        parser.error("--sizes must be positive")
    if args.mc_repeat < 1:
        parser.error(f"--mc-repeat must be >= 1, got {args.mc_repeat}")
    command = "python benchmarks/run.py" + "".join(
        f" {a}" for a in (sys.argv[1:] if argv is None else argv)
    )
    machine = machine_line()
    rows = plan(args)
    tables = Tables(args, rows)

    def write(done):
        text = tables.text(command, machine, done)
        if args.output:
            write_atomically(args.output, "# Benchmarks\n\n" + text)
        return text

    start = time.perf_counter()
    for k, row in enumerate(rows, 1):
        print(f"[{k}/{len(rows)}] {row.label} ...", file=sys.stderr, flush=True)
        # A row of K studies has K times the time.
        timeout = args.row_timeout * row.spec.get("studies", 1)
        row.result = run_row(row.spec, timeout)
        failure = _failure(row.result)
        print(
            f"[{k}/{len(rows)}] {row.label}: "
            + (
                failure
                or f"{row.result['wall']:.2f} s, "
                f"peak {row.result['peak_rss_mib']:.0f} MiB"
            )
            + f" ({time.perf_counter() - start:.0f} s so far)",
            file=sys.stderr,
            flush=True,
        )
        write(done=False)
    print(write(done=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
