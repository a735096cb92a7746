"""The uncertainty source: what a random Context of the diagram draws.

pydrake runs a Python system's own SetRandomState / SetRandomParameters
never (it dispatches neither to Python), so the randomness sits in Drake's
C++ primitive that has it: an ``AffineSystem`` whose one state, 0 in the
default Context, becomes a standard normal number under
``SetRandomContext``. Its bits seed the draw of a sample from the
scenario's ``uncertainty`` section (:func:`drake_formation.scenario.
draw_uncertainty`, as the Monte Carlo study draws), which flows to the
systems it changes as signals: the plants (true masses, inertias, initial
offsets), the planner (actuator gains) and the sensors (the noise stream).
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


def sample_seed(z: float) -> int | None:
    """Returns the generator seed (32 bits) that the seed holder's value
    ``z`` stands for: None for 0 (the default Context: nothing drawn), else
    a seed made from the bits of z."""
    if z == 0.0:
        return None
    bits = struct.unpack("<Q", struct.pack("<d", float(z)))[0]
    sequence = np.random.SeedSequence([bits])
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


def draws_of(uncertainty, count: int, seed: int | None) -> tuple:
    """Returns the draws of the sample ``seed`` (None: the nominal ones):
    (n, 6), every robot's (layout.DRAW_SIZE: mass and inertia scales, x, y
    (m) and heading (rad) offsets, actuator gain), and the controller gains
    (one per GAIN_DRAWS, NaN where ``uncertainty.controller`` sets none)."""
    out = np.tile(np.asarray(layout.NOMINAL_DRAWS), (count, 1))
    gains = np.full(len(GAIN_DRAWS), np.nan)
    if seed is None:
        return out, gains
    drawn = draw_uncertainty(uncertainty, count, RandomGenerator(seed))
    out[:, layout.MASS_SCALE] = drawn["mass_scale"]
    out[:, layout.INERTIA_SCALE] = drawn["rotational_inertia_scale"]
    offset = out[:, layout.INITIAL_OFFSET]
    offset[:, 0:2] = np.reshape(drawn["initial_position_offset"], (count, 2))
    offset[:, 2] = np.radians(drawn["initial_heading_offset_deg"])
    out[:, layout.DRAWN_GAIN] = drawn["actuator_gain"]
    for k, name in enumerate(GAIN_DRAWS):
        gains[k] = drawn["gains"].get(name, np.nan)
    return out, gains


class _SampleDraws:
    """The draws of the sample that the seed holder's value stands for.

    .. pydrake_system::

        name: SampleDraws
        input_ports:
        - seed_value
        output_ports:
        - draws_0
        - ...
        - draws_{n-1}
        - fleet_draws
        - gain_draws
        - sample_seed

    ``draws_i`` (6, layout.DRAW_SIZE) is robot i's, ``fleet_draws`` all of
    them (n x 6); ``gain_draws`` the controller gains (GAIN_DRAWS of
    drake_formation.scenario; NaN: not drawn); ``sample_seed`` the sample's
    generator seed (-1: nothing drawn). Computed once per value of the
    input (a cache entry).

    Scalar types: double, AutoDiffXd, Expression; the draws are constants
    in every type (a derivative does not see them).
    """

    def _declare(self, *, uncertainty, count: int):
        self._uncertainty, self._count = uncertainty, count
        self._seed_port = self.DeclareVectorInputPort("seed_value", 1)
        self._sample = _common.declare_cache(
            self,
            "sample",
            self._calc_sample,
            {self._seed_port.ticket()},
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
            "fleet_draws", layout.DRAW_SIZE * count, lambda s: s[1].ravel()
        )
        self._gains_port = port("gain_draws", len(GAIN_DRAWS), lambda s: s[2])
        self._seed_out = port(
            "sample_seed", 1, lambda s: [-1.0 if s[0] is None else float(s[0])]
        )

    def _calc_sample(self, context, value):
        z = _common.as_float(self._seed_port.Eval(context))[0]
        seed = sample_seed(z)
        draws, gains = draws_of(self._uncertainty, self._count, seed)
        draws.flags.writeable = False
        gains.flags.writeable = False
        value.set_value((seed, draws, gains))

    def sample(self, context) -> tuple:
        """Returns (seed or None, (n, 6) draws, gains) in this system's
        Context (see :func:`draws_of`)."""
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
        - gain_draws
        - sample_seed

    Inside: ``seed``, an ``AffineSystem`` (Drake's C++) holding one number,
    0 by default and a standard normal draw under ``SetRandomState``, into
    :class:`SampleDraws` ``draws``. The outputs are ``SampleDraws``'.

    Args:
        uncertainty: the scenario's ``uncertainty`` section.
        count: n robots.
    """

    def __init__(self, *, uncertainty, count: int):
        super().__init__()
        builder = DiagramBuilder()
        seed = builder.AddNamedSystem(
            "seed",
            AffineSystem(
                A=np.eye(1),
                B=np.zeros((1, 0)),
                f0=np.zeros(1),
                C=np.eye(1),
                D=np.zeros((1, 0)),
                y0=np.zeros(1),
                time_period=HOLD_PERIOD,
            ),
        )
        seed.configure_default_state(np.zeros(1))
        seed.configure_random_state(np.eye(1))
        draws = builder.AddNamedSystem(
            "draws", SampleDraws(uncertainty=uncertainty, count=count)
        )
        builder.Connect(seed.get_output_port(), draws.get_input_port(0))
        for k in range(draws.num_output_ports()):
            port = draws.get_output_port(k)
            builder.ExportOutput(port, port.get_name())
        builder.BuildInto(self)
        self._draws = draws

    def get_draws_output_port(self, robot: int):
        return self.GetOutputPort(f"draws_{robot}")

    def get_fleet_draws_output_port(self):
        return self.GetOutputPort("fleet_draws")

    def get_gain_draws_output_port(self):
        return self.GetOutputPort("gain_draws")

    def get_sample_seed_output_port(self):
        return self.GetOutputPort("sample_seed")

    def sample(self, root_context) -> tuple:
        """Returns (the sample's generator seed or None, (n, 6) draws,
        gains) in ``root_context`` (a Context of the Diagram this source is
        in; see :func:`draws_of`)."""
        return self._draws.sample(self._draws.GetMyContextFromRoot(root_context))
