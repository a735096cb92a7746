"""simulate(scenario) -> Result: run the closed loop in Drake's Simulator."""

import dataclasses
import math
import typing

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import EventStatus

from drake_formation import cache, memory
from drake_formation.analysis import metrics
from drake_formation.build import build_diagram
from drake_formation.closed_loop import (
    HELD_FIELDS,
    TELEMETRY_FIELDS,
    TELEMETRY_SIZE,
    TELEMETRY_SLICES,
)
from drake_formation.model import law, stability
from drake_formation.model.events import fleet_status
from drake_formation.model.formation import make_formation
from drake_formation.numbers import check_structure, write_numbers
from drake_formation.result import BLOCK, Result, RunNumbers, analyze, edge_active
from drake_formation.systems import layout
from drake_formation.systems.guard import runaway
from drake_formation.wiring import logger_period


def _log_times(duration: float, log_period: float) -> np.ndarray:
    """The log times: every multiple of log_period up to duration, s."""
    return log_period * np.arange(math.floor(duration / log_period + 1e-9) + 1)


def check_scenario(scenario) -> None:
    """Raises ScenarioError if the run would need more memory than this
    machine has available (:func:`drake_formation.memory.check_memory`),
    FormationError if the formation cannot be tracked (see
    SuperellipseFormation.check), at a grid of 2001 times and the log times,
    or if a desired trajectory or coupling is not finite at the 2001 times
    (e.g. |cos phi|^m underflowing to 0 for a large exponent m)."""
    from drake_formation.model.formation import FormationError

    memory.check_memory(scenario)
    times = np.linspace(0.0, scenario.duration, 2001)
    grid = np.union1d(times, _log_times(scenario.duration, scenario.log_period))
    formation = make_formation(scenario.formation, scenario.robots.count)
    formation.check(grid, axis_tolerance_deg=scenario.formation.axis_tolerance_deg)
    # A block of robot-times at a time, so that large fleets fit in memory.
    step = max(1, BLOCK // formation.count)
    with np.errstate(all="ignore"):
        for start in range(0, len(times), step):
            chunk = times[start : start + step]
            reference = formation.reference(chunk)
            for field in dataclasses.fields(reference):
                value = getattr(reference, field.name)
                bad = np.argwhere(~np.isfinite(value))
                if len(bad):
                    k, i = bad[0][:2]
                    raise FormationError(
                        f"formation: robot {i}'s {field.name} is not finite at "
                        f"t = {chunk[k]:g} s ({value[tuple(bad[0])]}): formation.a, "
                        "b, m, phase_deg or center overflow or underflow there "
                        "(e.g. |cos phi|^m for a large m)"
                    )


def simulate(
    scenario,
    *,
    progress: typing.Callable[[float], None] | None = None,
    extend=None,
    realtime_rate: float = 0.0,
    built=None,
    context=None,
) -> Result:
    """Simulates a scenario and returns its Result; prints nothing.

    The run is checked first (:func:`check_scenario`). Robots start at rest,
    at ``robots.initial_position`` or their desired position at t = 0.
    The Result holds every multiple of ``log_period`` up to ``duration``;
    in sampled mode ``force`` and the other held values at t_k are those
    computed at t_k and applied from t_k on. ``progress``, if given, is
    called now and then with the simulated time (s). ``extend(builder,
    formation)``, if given, adds systems of one's own to the closed loop
    (:func:`~drake_formation.build.build_diagram`; e.g. a live view,
    ``drake_formation.plots.meshcat_view.meshcat_view``). ``realtime_rate``
    > 0 slows the run to at most that many simulated seconds per second
    (to watch it; 0: as fast as it goes).

    After every integration step the robots' states are checked: a
    non-finite value, or a position error beyond
    ``runaway_position_error``, stops the run; the Result then holds what
    was logged until then, with ``complete`` False and ``stop_reason``.

    The diagram is built once per structure and kept
    (:mod:`drake_formation.cache`; with ``extend``, built for this run):
    each run starts from a new Context with the scenario's numbers written
    in (:func:`drake_formation.numbers.write_numbers`), bit for bit the
    default Context of a fresh build. ``built``, if given, is the diagram
    to run instead (a ClosedLoopDiagram of the scenario's structure, from
    ``build_diagram``); with ``context``, a Context of it at t = 0 (say,
    changed with ``built.set_parameter`` or ``built.set_initial_state``),
    the run starts from that Context as it is (and advances it), and the
    Result's V, sync errors and Theorem 1 margin use the numbers it holds
    (:class:`~drake_formation.result.RunNumbers`); the scenario gives the
    rest (duration, simulator, log) and the Result's ``scenario`` text.
    """
    check_scenario(scenario)
    if not (math.isfinite(realtime_rate) and realtime_rate >= 0.0):
        raise ValueError(f"realtime_rate must be >= 0, got {realtime_rate!r}")
    built = _diagram(scenario, extend, built, context)
    if context is None:
        context = _context(built, scenario)
    elif context.get_time() != 0.0:
        raise ValueError(
            f"context: its time is {context.get_time()!r} s; simulate runs from t = 0"
        )
    (numbers,) = RunNumbers.read(built, context)
    t, data, reasons, detected = _run(
        scenario, built, context, progress=progress, realtime_rate=realtime_rate
    )
    return _result(scenario, numbers, t, data[0], reasons[0], detected)


def _diagram(scenario, extend, built, context):
    """The diagram :func:`simulate` runs."""
    if built is None:
        if context is not None:
            raise ValueError("simulate: a context needs its diagram (built=)")
        if extend is None:
            return cache.diagram_for(scenario)
        return build_diagram(scenario, extend=extend)
    if extend is not None:
        raise ValueError("simulate: give extend or built, not both")
    if built.copies != 1:
        raise ValueError(
            f"simulate: built holds {built.copies} copies (simulate_batch)"
        )
    check_structure(built, scenario)
    return built


def _context(built, scenario):
    """A new Context of ``built`` holding ``scenario``'s numbers."""
    context = built.diagram.CreateDefaultContext()
    write_numbers(built, context, scenario)
    return context


def simulate_batch(
    scenario,
    seeds,
    samples,
    *,
    progress: typing.Callable[[float], None] | None = None,
    record_scenarios: bool = True,
    built=None,
) -> list:
    """Simulates B samples of ``scenario`` side by side in one Drake
    Simulator (the fleet build with B copies of the robots; see
    ``build_diagram(..., copies=B)``) and returns their Results.

    ``seeds`` are the samples' generator seeds (``montecarlo.sample_seed``)
    and ``samples`` their concrete scenarios (``montecarlo.scenario_of_seed``
    of each seed), from which each Result is analyzed. In sampled mode each
    Result equals ``simulate(sample)``: the copies share no signal, and a
    copy that runs away is frozen (``ClosedLoop.guard``) at the sample
    ``simulate`` would have stopped it (its Result then ends there, with
    ``complete`` False), while the others run on unchanged. In continuous
    mode the copies share the integrator's steps, so a Result equals
    ``simulate(sample)`` to the integrator's accuracy; if the integrator
    fails, this raises (RuntimeError) rather than fail every copy.
    ``progress`` as for :func:`simulate`. Without ``record_scenarios`` the
    Results' ``scenario`` text is left empty (it
    takes a fifth of a study's time to write). ``built``, if given, is a
    diagram of the scenario's structure with B copies to run (checked
    already); by default ``cache.diagram_for(scenario, copies=B)``: one
    diagram serves many batches, each from a new Context.
    """
    samples, seeds = list(samples), list(seeds)
    if len(samples) != len(seeds):
        raise ValueError(
            f"simulate_batch takes as many samples as seeds, got {len(samples)} "
            f"samples and {len(seeds)} seeds"
        )
    t, data, reasons, numbers = _run_batch(scenario, seeds, built, progress)
    return [
        _result(sample, copy, t, part, reason, None, record=record_scenarios)
        for sample, copy, part, reason in zip(
            samples, numbers, data, reasons, strict=True
        )
    ]


# Samples measured together by simulate_batch_metrics.
METRICS_CHUNK = 10


def simulate_batch_metrics(scenario, seeds, band: float, *, built=None, progress=None):
    """Simulates as :func:`simulate_batch` and returns, per seed's sample, (its
    ``metrics.sample_metrics`` with settling ``band``, m; its stop reason,
    "" if complete), without building the Results: the samples that ran to
    the end are measured together from their logged positions (the same
    figures but for summation order and the Theorem 1 margin's rounding), the
    others from their positions until they stopped (``{}`` for one that
    logged nothing). ``progress`` as for :func:`simulate`."""
    t, data, reasons, numbers = _run_batch(
        scenario, seeds, built, progress, read=_logged_positions, log="positions"
    )
    complete = [b for b, reason in enumerate(reasons) if not reason]
    figures = [{} for _ in numbers]
    if complete:
        q = data[0].reshape(len(t), len(numbers), -1, 2)
        formation = _formation_terms(numbers[0].plan, t)
    # A few samples at a time, so that their arrays stay in the CPU's cache
    # (faster than all at once; benchmarks/RESULTS.md).
    for start in range(0, len(complete), METRICS_CHUNK):
        part = complete[start : start + METRICS_CHUNK]
        measured = _batch_metrics(
            scenario, [numbers[b] for b in part], t, q[:, part], band, formation
        )
        for b, row in zip(part, measured, strict=True):
            figures[b] = row
    for b, reason in enumerate(reasons):
        q = data[1 + b]
        if reason and len(q):
            (figures[b],) = _batch_metrics(
                scenario,
                [numbers[b]],
                t[: len(q)],
                q[:, None],
                band,
                _formation_terms(numbers[b].plan, t[: len(q)]),
            )
    return list(zip(figures, reasons, strict=True))


def _run_batch(scenario, seeds, built, progress, read=None, log=True):
    """Runs a batch (:func:`simulate_batch`): returns (the log times, what
    ``read`` takes from the log, per copy its stop reason and its
    RunNumbers)."""
    seeds = list(seeds)
    if not seeds:
        raise ValueError("simulate_batch takes at least one seed, got none")
    if built is None:
        check_scenario(scenario)
        built = cache.diagram_for(scenario, copies=len(seeds), log=log)
    if built.uncertainty is None or built.copies != len(seeds):
        raise ValueError(
            f"simulate_batch: the diagram holds {built.copies} copies and "
            f"{'no' if built.uncertainty is None else 'an'} uncertainty source, "
            f"for {len(seeds)} seeds (one sample without an uncertainty "
            "section: use simulate)"
        )
    context = _context(built, scenario)
    built.uncertainty.set_sample_seeds(context, seeds)
    numbers = RunNumbers.read(built, context)
    t, data, reasons, _ = _run(scenario, built, context, progress=progress, read=read)
    return t, data, reasons, numbers


def _formation_terms(plan, t):
    """(the formation's reference at the times t, each robot's smallest
    eigenvalue of sym(c^-1 c') over them, (n,)) for :func:`_batch_metrics`:
    the same in every sample. The smallest eigenvalue of sym(M c^-1 c') is
    M times it (M > 0), so that each sample's margin is found from it."""
    reference = plan.formation.reference(t)
    margin = stability.theorem1_margin(reference.c, reference.c_dot, 1.0, 0.0)
    return reference, margin.min(axis=0)


def _batch_metrics(scenario, numbers, t, q, band, formation) -> list[dict]:
    """``metrics.batch_metrics`` of complete samples of one plan (their
    RunNumbers ``numbers``) from their logged positions q (T, B, n, 2), as
    analyze and sample_metrics would compute them one by one;
    ``formation`` is :func:`_formation_terms` at the times t."""
    q = q.swapaxes(0, 1)
    reference, smallest = formation
    # One plan for every copy: who is active is the same in all of them.
    plan = numbers[0].plan
    one = fleet_status(t, len(numbers[0].mass), plan.faults, plan.abandon)[0]
    active = np.broadcast_to(one, (len(numbers), *one.shape))
    e = reference.q_desired - q
    graph = scenario.graph()
    if graph.repair:
        graph = graph.repaired(active)
    eps = law.fleet_sync_errors(e=e, c=reference.c, active=active, graph=graph)
    masses = np.stack([copy.mass for copy in numbers])
    margin = np.stack([copy.K_r for copy in numbers]) + masses * smallest
    return metrics.batch_metrics(
        t,
        q,
        e,
        eps,
        active,
        margin.min(axis=1),
        band,
        sync_active=edge_active(active, graph),
    )


def _result(scenario, numbers, t, data, stop_reason, detected, record=True):
    result = analyze(
        scenario, numbers, t[: len(data)], data, detected=detected, record=record
    )
    result.complete = not stop_reason
    result.stop_reason = stop_reason
    return result


def _run(scenario, built, context, *, progress=None, realtime_rate=0.0, read=None):
    """Simulates ``built`` (a ClosedLoopDiagram of ``scenario``, B copies)
    from its root ``context`` over the scenario; returns (the log times,
    what ``read`` takes from the log (default: per copy its logged
    telemetry (T_b, n, TELEMETRY_SIZE), see :func:`_copies_telemetry`),
    per copy its stop reason ("" if complete), the planner's abandon
    times)."""
    simulator = Simulator(built.diagram, context)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    watch = _Watch(built, context, scenario.runaway_position_error)
    simulator.set_monitor(watch)
    simulator.Initialize()
    sampled = scenario.controller.mode == "sampled"
    # A logger sample at t_k sees the state before the updates due at t_k,
    # so the commands computed at t_k appear in the sample at t_k + h: run
    # past the end to have them for the last log time (by 1.5 h, so that
    # rounding of the sample times cannot drop that sample).
    h = logger_period(scenario.controller, scenario.log_period)
    end = scenario.duration + (1.5 * h if sampled else 0.0)
    # Advance in chunks (for progress) that end on sample times, so that the
    # integration steps, and hence the results, do not depend on them.
    samples = math.ceil(end / h - 1e-9)
    # Room for every sample at once: a growing log would copy itself.
    built.logger.FindMutableLog(context).Reserve(samples + 2)
    if built.safety_logger is not None:
        built.safety_logger.FindMutableLog(context).Reserve(samples + 2)
    chunks = np.unique(np.round(np.linspace(0, samples, min(100, samples) + 1)))
    # A diverging run overflows before the monitor sees it; the monitor
    # reports it (time, robot, quantity), so NumPy's warnings are noise here.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for k in chunks[1:]:
            t = min(k * h, end)
            try:
                simulator.AdvanceTo(float(t))
            except RuntimeError as error:
                # E.g. error control asking for a step below the minimum: a
                # stiff run, reported like a runaway. In a batch one copy's
                # stiffness must not fail the others: the caller runs them
                # one by one.
                message = (
                    f"t = {context.get_time():.6g} s: the integrator failed: "
                    + " ".join(str(error).split())[:300]
                )
                if built.copies > 1:
                    simulator.clear_monitor()
                    raise RuntimeError(
                        f"a batch of {built.copies}: {message}"
                    ) from None
                watch.fail(message)
            if watch.done:
                break
            if progress is not None:
                progress(float(min(t, scenario.duration)))
        watch.finish(context)
    # The monitor holds the Contexts, which hold the Simulator, which holds
    # the monitor: a cycle through C++ that Python's collector cannot see
    # (every run leaked its diagram and log: ~3 MB per 2-s sample).
    simulator.clear_monitor()
    detected = built.planner.abandon_times(built.planner.GetMyContextFromRoot(context))
    t = _log_times(scenario.duration, scenario.log_period)
    log = built.logger.FindLog(context)
    data = (read or _copies_telemetry)(built, log, t, h, sampled, watch.stop_times)
    if built.safety_logger is not None:  # never in a batch
        data = [
            _with_safety(
                built.safety_logger.FindLog(context),
                data[0],
                t,
                h,
                sampled,
                watch.stop_times[0],
            )
        ]
    return t, data, watch.stop_reasons, detected


def _with_safety(log, telemetry, t, h, sampled, stopped_at) -> np.ndarray:
    """Returns ``telemetry`` (T, n, TELEMETRY_SIZE) with the safety
    filter's telemetry (its log, SAFETY_TELEMETRY_SIZE per robot) after
    it, held like the commands (the sample after t_k in sampled mode)."""
    samples, rows = _log_rows(log, t, h, sampled, stopped_at)
    rows = rows[: len(telemetry)] + int(sampled)
    part = np.asarray(samples[rows]).reshape(len(rows), telemetry.shape[1], -1)
    return np.concatenate([telemetry, part], axis=2)


def _copies_telemetry(built, log, t, h, sampled, stop_times) -> list:
    """Per copy its logged telemetry (T_b, n, TELEMETRY_SIZE) (see
    :func:`_logged_telemetry`; T_b < T for a copy stopped early)."""
    n = built.count // built.copies
    # The copies that ran to the end are read together, the others alone.
    complete = None
    if None in stop_times:
        complete = _logged_telemetry(built, log, t, h, sampled)
    return [
        complete[:, b * n : (b + 1) * n]
        if stopped_at is None
        else _stopped_telemetry(built, log, t, h, sampled, b, stopped_at)
        for b, stopped_at in enumerate(stop_times)
    ]


def _stopped_telemetry(built, log, t, h, sampled, b, stopped_at) -> np.ndarray:
    """Copy b's logged telemetry until it stopped at ``stopped_at`` (s)."""
    n = built.count // built.copies
    return _logged_telemetry(
        built,
        log,
        t,
        h,
        sampled,
        stopped_at=stopped_at,
        robots=slice(b * n, (b + 1) * n),
    )


def _logged_positions(built, log, t, h, sampled, stop_times) -> list:
    """[every copy's logged positions (T, B n, 2), then per copy its
    positions (T_b, n, 2) until it stopped, if it stopped early (else
    None)]: what batch metrics read (a log of the positions suffices)."""
    n = built.count // built.copies
    # Read whole only if some copy ran to the end (the rows of the last
    # times are not in the log of a run that stopped).
    last = None if None in stop_times else max(stop_times)
    samples, rows = _log_rows(log, t, h, sampled, last)
    q = built.positions(samples, rows)
    stopped = []
    for b, stopped_at in enumerate(stop_times):
        if stopped_at is not None:
            rows = _log_rows(log, t, h, sampled, stopped_at)[1]
            stopped.append(q[: len(rows), b * n : (b + 1) * n])
        else:
            stopped.append(None)
    return [q, *stopped]


def _log_rows(log, t, h, sampled, stopped_at=None):
    """(the log's samples as rows, the row logged at each of the times t
    (only those up to ``stopped_at``, s, if given))."""
    # The log keeps one sample after another: rows of this view are samples.
    samples = log.data().T
    times = np.array(log.sample_times())
    if stopped_at is not None:
        times = times[times <= stopped_at + 1e-9 * h]
    if sampled:
        times = times[:-1]
    if stopped_at is not None:
        t = t[t <= times[-1] + 1e-9 * h] if len(times) else t[:0]
    return samples, np.searchsorted(times, t - 1e-9 * h)


def _logged_telemetry(
    built, log, t, h, sampled, *, stopped_at=None, robots=slice(None)
) -> np.ndarray:
    """Returns (T', n, TELEMETRY_SIZE): the logged telemetry of ``robots``
    at the log times ``t`` (T' = T, or fewer for robots whose run stopped
    early at ``stopped_at``, s: what a run stopped then would have logged).

    In sampled mode the held fields at t_k are those of the sample after
    t_k (see ``simulate``). Copied a block of times at a time, so that
    a large fleet's log is not copied whole.
    """
    samples, rows = _log_rows(log, t, h, sampled, stopped_at)
    count = len(range(built.count)[robots])
    out = np.empty((len(rows), count, TELEMETRY_SIZE))
    step = max(1, BLOCK // built.count)
    for name, _ in TELEMETRY_FIELDS:
        after = int(sampled and name in HELD_FIELDS)
        for start in range(0, len(rows), step):
            block = rows[start : start + step] + after
            out[start : start + len(block), :, TELEMETRY_SLICES[name]] = (
                built.telemetry_field(samples, name, block)[:, robots]
            )
    return out


class _Watch:
    """The simulator's monitor: stops watching a copy of the robots (the
    run, for one copy) on a non-finite state or a runaway, and says why and
    when in ``stop_reasons`` and ``stop_times`` (one per copy; "" and None
    while it runs). The run stops once every copy has stopped.

    With a batch's guard (``ClosedLoop.guard``), a step that ends at one of
    the guard's check times is left to the guard, which makes the same test
    on the same state at the start of the next step (testing there too
    cost a batch a few per cent of its time): a copy it
    freezes stops at the time it froze, as the monitor would have stopped
    it, with the same reason (a frozen copy's state stands still). Other
    steps' ends and the run's end (:meth:`finish`) are tested here."""

    QUANTITIES = ("x", "y", "theta", "x'", "y'", "theta'")

    def __init__(self, built, root_context, bound: float):
        self._built, self._bound = built, bound
        self._contexts = [p.GetMyContextFromRoot(root_context) for p in built.plants]
        self._planner_context = built.planner.GetMyContextFromRoot(root_context)
        self._copies = built.copies
        self._guard = built.guard
        if self._guard is not None:
            self._guard_context = self._guard.GetMyContextFromRoot(root_context)
        self.stop_reasons = [""] * self._copies
        self.stop_times = [None] * self._copies

    @property
    def done(self) -> bool:
        return all(self.stop_reasons)

    def fail(self, reason: str) -> None:
        """Stops every copy still running, for ``reason``."""
        t = self._contexts[0].get_time()
        for b in range(self._copies):
            if not self.stop_reasons[b]:
                self.stop_reasons[b], self.stop_times[b] = reason, t

    def __call__(self, root_context):
        t = root_context.get_time()
        x = None
        if self._guard is not None:
            frozen = self._guard.frozen_times(self._guard_context)
            for b in np.flatnonzero(np.isfinite(frozen)):
                if not self.stop_reasons[b]:
                    x = self._states() if x is None else x
                    self._stop(b, float(frozen[b]), x[b])
            if self._guard.at_check(t):
                return self._status()
        self._test(t, self._states() if x is None else x)
        return self._status()

    def finish(self, root_context) -> None:
        """Tests the state the run ended with (no step's end left to the
        guard goes untested)."""
        if not self.done:
            self._test(root_context.get_time(), self._states())

    def _states(self) -> np.ndarray:
        return np.concatenate(
            [c.get_continuous_state_vector().CopyToVector() for c in self._contexts]
        ).reshape(self._copies, -1, layout.STATE_SIZE)

    def _q_desired(self, t: float) -> np.ndarray:
        reference = self._built.planner.fleet_reference(t, self._planner_context)
        return reference[:, layout.Q_DESIRED]

    def _test(self, t: float, x) -> None:
        q_desired = self._q_desired(t)
        # All copies at once; one by one only where something is wrong.
        for b in np.flatnonzero(runaway(x, q_desired, self._bound)):
            if not self.stop_reasons[b]:
                self._stop(b, t, x[b], q_desired)

    def _stop(self, b: int, t: float, x, q_desired=None) -> None:
        if q_desired is None:
            q_desired = self._q_desired(t)
        self.stop_reasons[b] = self._check(t, x, q_desired)
        self.stop_times[b] = t

    def _status(self):
        if self.done:
            return EventStatus.ReachedTermination(
                self._built.diagram, self.stop_reasons[0]
            )
        return EventStatus.Succeeded()

    def _check(self, t, x, q_desired) -> str:
        bad = ~np.isfinite(x)
        if np.any(bad):
            robot, k = np.argwhere(bad)[0]
            return (
                f"t = {t:.6g} s: robot {robot}'s {self.QUANTITIES[k]} is {x[robot, k]}"
            )
        error = np.linalg.norm(q_desired - x[:, layout.POSITION], axis=1)
        robot = int(np.argmax(error))
        # runaway's test (squared, by components), so that the reason is
        # never empty where runaway found one.
        if runaway(x[None], q_desired, self._bound)[0]:
            return (
                f"t = {t:.6g} s: robot {robot}'s position error is "
                f"{error[robot]:.6g} m, beyond runaway_position_error = "
                f"{self._bound:g} m"
            )
        return ""
