"""The memory a run needs, estimated before it starts (:func:`check_memory`),
against what this machine has available.

Most of a large fleet's memory is its log. Drake's ``VectorLogSink`` holds
a ``VectorLog`` of ``kDefaultCapacity`` (1000) samples of its input from
the start, in the system and again in each Context, whatever the run's
length: 1000 x 21 numbers per robot for the telemetry, 168 kB a robot per
copy. Then the Result's arrays and the telemetry that ``analyze`` reads,
per robot and log sample. The per-robot build adds each robot's sub-Diagram
and its Context. Measured peaks (``/usr/bin/time -f %M``, ``simulate
paper_sync --set robots.mass=1 --set formation.coupling=curve_frame --set
duration=D``): fleet, D = 0.01 s, 847, 1465 and 2700 MiB at 2000, 4000
and 8000 robots; fleet, 1037 MiB at 2000 robots and D = 2 s, 1164 MiB at
1000 robots and D = 10 s; per_robot, D = 0.01 s, 372 and 634 MiB at 250 and
500 robots. The estimate is within 9% of each.
"""

import math

from drake_formation.closed_loop import TELEMETRY_SIZE
from drake_formation.scenario import ScenarioError
from drake_formation.systems.safety import SAFETY_TELEMETRY_SIZE
from drake_formation.wiring import logger_period

# Drake's VectorLog::kDefaultCapacity: the samples a log holds from the start.
LOG_CAPACITY = 1000
# Per robot and log sample: the telemetry that analyze reads (21 numbers;
# the Result's states and commands are views of it) and the Result's own
# arrays (about 15), rounded up.
RESULT_NUMBERS = 40
# Per robot, the systems and their Contexts: the fleet's vectors and
# ports; the per-robot build's sub-Diagram of a robot.
ROBOT_BYTES = {"fleet": 60e3, "per_robot": 720e3}
# The interpreter, NumPy and pydrake, imported.
BASE_BYTES = 150e6


def run_bytes(scenario) -> float:
    """Returns the estimated peak memory of ``simulate(scenario)``, bytes."""
    n = scenario.robots.count
    width = TELEMETRY_SIZE
    if scenario.safety.min_distance > 0:  # the filter's logger too
        width += SAFETY_TELEMETRY_SIZE
    log_times = math.floor(scenario.duration / scenario.log_period + 1e-9) + 1
    period = logger_period(scenario.controller, scenario.log_period)
    samples = math.ceil(scenario.duration / period) + 3
    # The system's log and the run's Context's (grown to the run's samples).
    log = (LOG_CAPACITY + max(LOG_CAPACITY, samples)) * width * n * 8
    result = log_times * n * RESULT_NUMBERS * 8
    return BASE_BYTES + log + result + ROBOT_BYTES[scenario.build] * n


def available_bytes() -> float | None:
    """Returns the memory this machine has available (Linux's MemAvailable),
    bytes, or None where it cannot tell."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_memory(scenario) -> None:
    """Raises ScenarioError (one line) if ``simulate(scenario)`` would need
    more memory than this machine has available (:func:`run_bytes`)."""
    needed, available = run_bytes(scenario), available_bytes()
    if available is None or needed <= available:
        return
    gib = 2.0**30
    raise ScenarioError(
        f"robots.count = {scenario.robots.count}: the run needs about "
        f"{needed / gib:.1f} GiB (estimated: mostly its log, "
        f"{scenario.robots.count} robots x {TELEMETRY_SIZE} numbers x at least "
        f"{LOG_CAPACITY} samples), and this machine has {available / gib:.1f} GiB "
        "available: fewer robots, or a shorter duration or longer log_period"
    )
