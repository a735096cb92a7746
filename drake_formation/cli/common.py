"""What the commands share: exit codes, output checks, the scenario they
run and a progress line."""

import os
import sys
import time

from drake_formation.scenario import (
    select_scenarios,
)

PROG = "drake-formation"


EXIT_BAD_INPUT = 2


EXIT_STOPPED = 3  # the run stopped early (non-finite state or runaway)


EXIT_INTERRUPTED = 130


class InputError(Exception):
    """Bad input found by the command itself (e.g. an unwritable output)."""


def output_folder(path: str, option: str) -> str:
    """Checks the output folder ``path`` given by ``option``, creating it if
    its parent exists; returns ``path``."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise InputError(f"{option} is not a folder: {path}")
    if not os.path.isdir(path):
        parent = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(parent):
            raise InputError(f"{option}'s parent folder does not exist: {parent}")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise InputError(f"{option}'s parent folder is not writable: {parent}")
        os.mkdir(path)
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{option} is not writable: {path}")
    return path


def output_file(path: str, option: str) -> str:
    """Checks that the output file ``path`` given by ``option`` can be
    written: its folder exists and is writable; returns ``path``."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"{option} folder does not exist: {folder}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{option} folder is not writable: {folder}")
    if os.path.isdir(path):
        raise InputError(f"{option} is a folder, expected a file: {path}")
    return path


def one_scenario(args):
    """Returns (name, Scenario): the one scenario SCENARIO/--scenario name."""
    if args.source is None and args.scenario is None:
        raise InputError(
            f"{args.command} needs a scenario: a bundled one's name (see "
            f"`{PROG} list`) or a YAML file, e.g. {PROG} {args.command} paper_sync"
        )
    scenarios = select_scenarios(
        args.source, name=args.scenario, overrides=args.overrides
    )
    if len(scenarios) > 1:
        where = args.source or "the bundled files"
        raise InputError(
            f"{args.command} needs one scenario, found {len(scenarios)} in "
            f"{where} ({', '.join(scenarios)}); choose one with --scenario NAME"
        )
    (item,) = scenarios.items()
    return item


class Progress:
    """A one-line progress report on stderr: simulated time and wall time."""

    def __init__(self, name: str, duration: float, enabled: bool):
        self._name, self._duration = name, duration
        self._enabled = enabled
        self._tty = sys.stderr.isatty()
        self._start = time.perf_counter()
        self._last = -1.0
        self._last_t = 0.0

    def __call__(self, t: float) -> None:
        if not self._enabled or t <= self._last_t:
            return
        now = time.perf_counter()
        # On a terminal redraw often; in a log, write a line every 10 s.
        interval = 0.2 if self._tty else 10.0
        if now - self._last < interval and t < self._duration:
            return
        self._last, self._last_t = now, t
        elapsed = now - self._start
        fraction = t / self._duration if self._duration > 0 else 1.0
        eta = elapsed / fraction * (1.0 - fraction) if fraction > 0 else float("nan")
        line = (
            f"{self._name}: {t:.2f} / {self._duration:g} s simulated, "
            f"{elapsed:.1f} s elapsed, ~{eta:.0f} s left"
        )
        end = "\r" if self._tty and t < self._duration else "\n"
        print(line.ljust(78), end=end, file=sys.stderr, flush=True)
