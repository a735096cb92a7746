"""The uncertainty source: what a random Context of the diagram draws.

pydrake runs a Python system's own SetRandomState / SetRandomParameters
never (it dispatches neither to Python), so the randomness sits in Drake's
C++ primitive that has it: an ``AffineSystem`` whose state holds, per
sample, a number z (0 in the default Context, a standard normal draw under
``SetRandomContext``) and a seed s (-1 unless set, see
:meth:`UncertaintySource.set_sample_seeds`). The seed, s where set and else
made from the bits of z, draws a sample from the scenario's ``uncertainty``
section (:func:`drake_formation.scenario.draw_uncertainty`, as the Monte
Carlo study draws), which flows to the systems it changes as signals: the
plants (true masses, inertias, initial offsets) and the network delays of
their states (the same offsets), the planner (actuator gains), the
controllers (gains) and the sensors (the noise stream).

A source of B ``copies`` draws B samples, one per copy of the robots (the
Monte Carlo batch): its vectors hold copy after copy.
"""

import struct

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import AffineSystem

from drake_formation.scenario import GAIN_DRAWS, draw_uncertainty
from drake_formation.systems import _common, layout

# The seed holder is a discrete system (so that what follows from it is
# computed once, not at every step) whose update, x <- x, never changes it;
# at this period it runs once, at t = 0.
HOLD_PERIOD = 1e9  # s


def seed_of_value(z: float) -> int | None:
    """Returns the generator seed (32 bits) that the seed holder's value
    ``z`` stands for: None for 0 (the default Context: nothing drawn), else
    a seed made from the bits of z."""
    if z == 0.0:
        return None
    bits = struct.unpack("<Q", struct.pack("<d", float(z)))[0]
    sequence = np.random.SeedSequence([bits])
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


def draws_of(uncertainty, count: int, seed: int | None) -> np.ndarray:
    """Returns (n, layout.DRAW_SIZE): every robot's draws of the sample
    ``seed`` (mass and inertia scales, x, y (m) and heading (deg) offsets,
    actuator gain, then the controller gains of GAIN_DRAWS, NaN where
    ``uncertainty.controller`` sets none), or layout.NOMINAL_DRAWS for
    None."""
    out = np.tile(np.asarray(layout.NOMINAL_DRAWS), (count, 1))
    if seed is None:
        return out
    drawn = draw_uncertainty(uncertainty, count, RandomGenerator(seed))
    out[:, layout.MASS_SCALE] = drawn["mass_scale"]
    out[:, layout.INERTIA_SCALE] = drawn["rotational_inertia_scale"]
    offset = out[:, layout.INITIAL_OFFSET]
    offset[:, 0:2] = np.reshape(drawn["initial_position_offset"], (count, 2))
    offset[:, 2] = drawn["initial_heading_offset_deg"]
    out[:, layout.DRAWN_GAIN] = drawn["actuator_gain"]
    gains = out[:, layout.DRAWN_GAINS]
    for k, name in enumerate(GAIN_DRAWS):
        gains[:, k] = drawn["gains"].get(name, np.nan)
    return out


class _SampleDraws:
    """The draws of the samples that the seed holder's values stand for.

    .. pydrake_system::

        name: SampleDraws
        input_ports:
        - seed_values
        output_ports:
        - draws_0
        - ...
        - draws_{n-1}
        - fleet_draws
        - sample_seed

    ``seed_values`` is [z (B), s (B)] of the seed holder; sample b's seed is
    s_b where s_b >= 0, else :func:`seed_of_value` of z_b. ``draws_i``
    (layout.DRAW_SIZE) is robot i's (of copy 0), ``fleet_draws`` every
    robot's, copy after copy (B n x DRAW_SIZE); ``sample_seed`` each copy's
    generator seed (B; -1: nothing drawn). Computed once per value of the
    input (a cache entry).

    Scalar types: double, AutoDiffXd, Expression; the draws are constants
    in every type (a derivative does not see them).
    """

    def _declare(self, *, uncertainty, count: int, copies: int = 1):
        self._uncertainty, self._count, self._copies = uncertainty, count, copies
        self._seed_port = self.DeclareVectorInputPort("seed_values", 2 * copies)
        self._sample = _common.declare_cache(
            self, "sample", self._calc_sample, {self._seed_port.ticket()}
        )
        ticket = {self._sample.ticket()}

        def port(name, size, value):
            return self.DeclareVectorOutputPort(
                name,
                size,
                lambda context, output: output.SetFromVector(
                    value(self._sample.Eval(context))
                ),
                prerequisites_of_calc=ticket,
            )

        self._ports = [
            port(f"draws_{i}", layout.DRAW_SIZE, lambda s, i=i: s[1][i])
            for i in range(count)
        ]
        self._fleet_port = port(
            "fleet_draws", layout.DRAW_SIZE * count * copies, lambda s: s[1].ravel()
        )
        self._seed_out = port(
            "sample_seed",
            copies,
            lambda s: [-1.0 if seed is None else float(seed) for seed in s[0]],
        )

    def _calc_sample(self, context, value):
        values = _common.as_float(self._seed_port.Eval(context))
        z, s = values[: self._copies], values[self._copies :]
        seeds = tuple(
            int(s_b) if s_b >= 0 else seed_of_value(z_b)
            for z_b, s_b in zip(z, s, strict=True)
        )
        draws = np.concatenate(
            [draws_of(self._uncertainty, self._count, seed) for seed in seeds]
        )
        draws.flags.writeable = False
        value.set_value((seeds, draws))

    def sample(self, context) -> tuple:
        """Returns (each copy's seed or None, (B n, DRAW_SIZE) draws) in this
        system's Context."""
        return self._sample.Eval(context)


SampleDraws_ = _common.scalar_template(_SampleDraws)
SampleDraws = SampleDraws_[None]


class UncertaintySource(Diagram):
    """What a random Context draws from a scenario's ``uncertainty``.

    .. pydrake_system::

        name: UncertaintySource
        output_ports:
        - draws_0
        - ...
        - draws_{n-1}
        - fleet_draws
        - sample_seed

    Inside: ``seed``, an ``AffineSystem`` (Drake's C++) holding [z (B),
    s (B)]: z is 0 by default and standard normal draws under
    ``SetRandomState``, s is -1 in both (set it with
    :meth:`set_sample_seeds`); into :class:`SampleDraws` ``draws``, whose
    outputs these are.

    Args:
        uncertainty: the scenario's ``uncertainty`` section.
        count: n robots (per copy).
        copies: B samples drawn side by side (the Monte Carlo batch).
    """

    def __init__(self, *, uncertainty, count: int, copies: int = 1):
        super().__init__()
        builder = DiagramBuilder()
        size = 2 * copies
        seed = builder.AddNamedSystem(
            "seed",
            AffineSystem(
                A=np.eye(size),
                B=np.zeros((size, 0)),
                f0=np.zeros(size),
                C=np.eye(size),
                D=np.zeros((size, 0)),
                y0=np.zeros(size),
                time_period=HOLD_PERIOD,
            ),
        )
        seed.configure_default_state(np.r_[np.zeros(copies), -np.ones(copies)])
        seed.configure_random_state(np.diag(np.r_[np.ones(copies), np.zeros(copies)]))
        draws = builder.AddNamedSystem(
            "draws",
            SampleDraws(uncertainty=uncertainty, count=count, copies=copies),
        )
        builder.Connect(seed.get_output_port(), draws.get_input_port(0))
        for k in range(draws.num_output_ports()):
            port = draws.get_output_port(k)
            builder.ExportOutput(port, port.get_name())
        builder.BuildInto(self)
        self._seed, self._draws, self._copies = seed, draws, copies

    def get_draws_output_port(self, robot: int):
        return self.GetOutputPort(f"draws_{robot}")

    def get_fleet_draws_output_port(self):
        return self.GetOutputPort("fleet_draws")

    def get_sample_seed_output_port(self):
        return self.GetOutputPort("sample_seed")

    def set_sample_seeds(self, root_context, seeds) -> None:
        """Makes ``root_context`` (a Context of the Diagram this source is
        in) hold the samples of generator ``seeds`` (one per copy, 32-bit
        integers; None: nominal), as the Monte Carlo study draws them."""
        seeds = list(seeds)
        if len(seeds) != self._copies:
            raise ValueError(f"expected {self._copies} seeds, got {len(seeds)}")
        z = np.zeros(self._copies)
        s = np.array([-1.0 if seed is None else float(seed) for seed in seeds])
        if np.any((s < -1) | (s >= 2**32) | (s != np.round(s))):
            raise ValueError(f"seeds must be 32-bit integers, got {seeds}")
        self._seed.GetMyMutableContextFromRoot(root_context).SetDiscreteState(
            np.r_[z, s]
        )

    def sample(self, root_context) -> tuple:
        """Returns (each copy's generator seed or None, (B n, DRAW_SIZE)
        draws) in ``root_context`` (a Context of the Diagram this source is
        in; see :func:`draws_of`)."""
        return self._draws.sample(self._draws.GetMyContextFromRoot(root_context))
