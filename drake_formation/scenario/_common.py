"""What schema, loading and validation all need: the error type, the limits
that keep a run computable, and one-line renderings of values."""

import dataclasses
import difflib
import reprlib

import numpy as np
from pydrake.common.schema import Deterministic, Gaussian, Uniform, UniformDiscrete
from pydrake.systems.analysis import SimulatorConfig

from drake_formation.model.schedules import Schedule

# Limits that keep a run computable; they are not physical limits, and every
# scenario of interest lies far inside them. Every real number is at most
# LARGEST in magnitude and a quantity that must be > 0 is at least SMALLEST
# (in its unit), so that products, squares and reciprocals of a few of them
# (M c^-1 u', 1/m, a^2 + b^2, rate^2) stay finite. A run has at most
# MAX_ROBOTS robots, at most MAX_STEPS control periods, integration steps
# (duration / max_step_size) or log samples, and at most MAX_ROBOT_STEPS
# robots x steps (what the logger holds: about 100 bytes per robot-step).
# A run paced by simulator_config.target_realtime_rate must finish within
# MAX_PACED_WALL_TIME seconds of wall time.
LARGEST = 1e9
SMALLEST = 1e-9
MAX_ROBOTS = 100_000
MAX_STEPS = 10_000_000
MAX_ROBOT_STEPS = 100_000_000
MAX_PACED_WALL_TIME = 86_400.0
# The longest scenario file, YAML text or --set VALUE: PyYAML's pure-Python
# parser takes about 5 s per MB, twice (reading, then loading the typed data).
MAX_DOCUMENT_CHARS = 1_000_000

# Error messages show at most this much of a value (YAML aliases can nest a
# list that would print as gigabytes).
_SHOW = reprlib.Repr()
_SHOW.maxlevel, _SHOW.maxlist, _SHOW.maxdict = 3, 12, 8
_SHOW.maxstring = _SHOW.maxlong = _SHOW.maxother = 80


class ScenarioError(ValueError):
    """A scenario is malformed; the message names the field path and value."""


# The pydrake schema distributions a YAML tag may name (see schema.Distribution).
DISTRIBUTIONS = (Deterministic, Gaussian, Uniform, UniformDiscrete)


def show(value) -> str:
    """Returns ``value`` as the user would recognize it from YAML, one line."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    text = _SHOW.repr(value.tolist() if isinstance(value, np.ndarray) else value)
    text = " ".join(text.split())
    return text if len(text) <= 80 else text[:77] + "..."


def join(path: str, key) -> str:
    """Returns the dotted path of ``key`` inside ``path``."""
    return str(key) if not path else f"{path}.{key}"


def one_line(error: Exception) -> str:
    return " ".join(str(error).split())


def is_sequence(value) -> bool:
    return isinstance(value, list | tuple | np.ndarray)


def is_number(value) -> bool:
    return isinstance(value, int | float | np.floating | np.integer) and not (
        isinstance(value, bool | np.bool_)
    )


def plain(value):
    """Returns ``value`` comparable by ==: bound Drake structs (SimulatorConfig,
    distributions) and dataclasses holding them become tuples of fields."""
    if isinstance(value, (SimulatorConfig, *DISTRIBUTIONS)):
        fields = type(value).__fields__
        return (type(value).__name__, *(plain(getattr(value, f.name)) for f in fields))
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return tuple(plain(getattr(value, f.name)) for f in dataclasses.fields(value))
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value


def as_schedule(value) -> Schedule:
    """Returns ``value`` as a Schedule; a bare number is a constant."""
    if isinstance(value, Schedule):
        return value
    return Schedule(initial=float(value))


def count_message(path: str, value, count: int) -> str:
    return f"{path} has {len(value)} entries, expected robots.count = {count}"


def per_robot(path: str, value, count: int) -> np.ndarray:
    """Returns a float array of shape (count,) from one number or a list."""
    if is_sequence(value):
        if len(value) != count:
            raise ScenarioError(count_message(path, value, count))
        return np.array(value, dtype=float)
    return np.full(count, float(value))


def suggestion(path: str, key, known) -> str:
    close = difflib.get_close_matches(str(key), list(known), n=1)
    return f"; did you mean {join(path, close[0])!r}?" if close else ""
