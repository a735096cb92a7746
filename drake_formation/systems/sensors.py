"""Measurement noise on what each robot reads of itself and its neighbours."""

import numpy as np
from pydrake.systems.framework import BasicVector_

from drake_formation.systems import _common

# Each robot's noise vector: own position (2, m) and velocity (2, m/s), then
# those it reads of each neighbour slot (the ring's: robot i-1, then i+1).
NOISE_SIZE = 12
SELF, PREV, NEXT = slice(0, 4), slice(4, 8), slice(8, 12)


def neighbor_slice(slot: int) -> slice:
    """Where neighbour slot ``slot``'s noise sits in a robot's noise vector."""
    return slice(4 * (slot + 1), 4 * (slot + 2))


def noise_size(slots: int = 2) -> int:
    """A robot's noise vector's size with ``slots`` neighbour slots."""
    return 4 * (slots + 1)


def _silent(numbers) -> bool:
    """Whether [seed, position noise, velocity noise] draws no noise."""
    return not np.any(numbers[1:] > 0)


# Control samples whose noise is drawn together.
NOISE_BLOCK = 256


class _MeasurementNoise:
    """Seeded Gaussian noise on every robot's readings, per control sample.

    .. pydrake_system::

        name: MeasurementNoise
        input_ports:
        - sample_seed (with drawn)
        output_ports:
        - noise_0
        - ...
        - noise_{n-1}
        - fleet_noise

    ``noise_i`` (12; 4 (1 + slots) in general) is what robot i adds to its
    own position and velocity and to those of its neighbours (the ring's
    i-1 and i+1; a graph's slot by slot) when it reads them at the sample
    t_k = k h; ``fleet_noise`` is all of them (n x 12). The noise is a pure
    function of k and ``seed``: samples are drawn NOISE_BLOCK at a time from
    ``numpy.random.default_rng([seed, block])`` and memoized in each Context
    (a cache entry that nothing invalidates), so every Context and both
    builds see the same numbers and Contexts do not evict each other's.
    With both deviations 0 the outputs are constant zeros (no state; each
    computed once per Context). With ``drawn``, a ``sample_seed`` input
    (from systems.uncertainty) replaces ``seed`` where it is >= 0.

    Args:
        count: n robots. period: h, s.
        position_noise: standard deviation on each position coordinate, m.
        velocity_noise: standard deviation on each velocity coordinate, m/s.
        seed: a non-negative integer.
        drawn: whether the ``sample_seed`` input can replace ``seed``.
        copies: B copies of the robots side by side (the Monte Carlo batch),
            each with its own stream (``sample_seed`` holds B seeds);
            ``fleet_noise`` holds B n robots, copy after copy.
        slots: neighbour slots per robot (graphs.Graph; the ring's 2).

    Its numbers, [seed, position_noise, velocity_noise], are the Context's
    numeric parameter (:meth:`set_numbers`); whether there is noise at all
    is its structure.

    Scalar types: double, AutoDiffXd, Expression; the draws are the same
    numbers in every type (constants: a derivative does not see them).
    """

    def _declare(
        self,
        *,
        count: int,
        period: float,
        position_noise: float,
        velocity_noise: float,
        seed: int,
        drawn: bool = False,
        copies: int = 1,
        slots: int = 2,
    ):
        self._count, self._period = count, period
        self._copies = int(copies)
        self._ops = _common.ops(self._T, one_robot=True)
        self._size = size = noise_size(slots)
        numbers = self._numbers(seed, position_noise, velocity_noise)
        self._default = numbers
        self._silent = _silent(numbers)
        # [seed, position noise (m), velocity noise (m/s)]: see set_numbers.
        self.DeclareNumericParameter(BasicVector_[self._T](numbers))
        if self._silent:
            # Zeros that never change: computed once per Context (nothing
            # invalidates them), then read from Drake's cache; no state, so
            # that a continuous-mode diagram can be linearized.
            def zeros(size, name):
                return self.DeclareVectorOutputPort(
                    name,
                    size,
                    lambda context, output: output.SetFromVector(np.zeros(size)),
                    prerequisites_of_calc={self.nothing_ticket()},
                )

            self._ports = [zeros(size, f"noise_{i}") for i in range(count)]
            self._fleet_port = zeros(size * count * copies, "fleet_noise")
            return
        # [seeds and numbers, block index, its draws]
        self._memo = _common.declare_memo(self, lambda: [None, None, None])
        prerequisites = {self.time_ticket(), self.all_parameters_ticket()}
        self._seed_port = None
        if drawn:
            self._seed_port = self.DeclareVectorInputPort("sample_seed", copies)
            prerequisites.add(self._seed_port.ticket())
        self._ports = [
            self.DeclareVectorOutputPort(
                f"noise_{i}",
                size,
                lambda context, output, i=i: output.SetFromVector(
                    self.noise(_common.time(context), context)[i]
                ),
                prerequisites_of_calc=prerequisites,
            )
            for i in range(count)
        ]
        self._fleet_port = self.DeclareVectorOutputPort(
            "fleet_noise",
            size * count * copies,
            lambda context, output: output.SetFromVector(
                self.noise(_common.time(context), context).ravel()
            ),
            prerequisites_of_calc=prerequisites,
        )

    @staticmethod
    def _numbers(seed, position_noise, velocity_noise) -> np.ndarray:
        seed = int(seed)
        if not 0 <= seed < 2**53:
            raise ValueError(f"random_seed must be in [0, 2^53), got {seed}")
        return np.array([seed, position_noise, velocity_noise], dtype=float)

    def set_numbers(self, context, *, position_noise, velocity_noise, seed) -> None:
        """Writes the constructor's numbers (units as there) into ``context``
        (this system's): its parameters. Whether there is noise at all is
        the structure: ValueError if the deviations say otherwise."""
        numbers = self._numbers(seed, position_noise, velocity_noise)
        if _silent(numbers) != self._silent:
            raise ValueError(
                "measurement noise was built "
                + ("off" if self._silent else "on")
                + ": build a diagram for the other case"
            )
        context.get_mutable_numeric_parameter(0).SetFromVector(numbers)

    def get_noise_output_port(self, robot: int):
        return self._ports[robot]

    def get_fleet_noise_output_port(self):
        return self._fleet_port

    def get_sample_seed_input_port(self):
        """The ``sample_seed`` input, or None (not ``drawn``, or silent)."""
        return getattr(self, "_seed_port", None)

    def noise(self, t: float, context=None) -> np.ndarray:
        """Returns (B n, 4 (1 + slots)): every robot's reading noise at the
        sample of t, copy after copy, through the memo of ``context`` (this
        system's Context) if given: then a read-only view of the memo, valid
        until the memo draws another block. Without a Context, every call
        draws the whole NOISE_BLOCK of samples that holds t (the stream is
        drawn a block at a time)."""
        n, copies = self._count, self._copies
        if self._silent:
            return np.zeros((n * copies, self._size))
        k = int(np.floor(t / self._period + 1e-9))
        block, offset = divmod(k, NOISE_BLOCK)
        drawn = None
        if context is None:
            numbers = self._default
        else:
            numbers = _common.as_float(self._ops.parameters(context))
            if self._seed_port is not None:
                drawn = _common.as_float(self._seed_port.Eval(context))
        key = numbers.tobytes() + (b"" if drawn is None else drawn.tobytes())
        memo = [None] * 3 if context is None else self._memo.Eval(context)
        if memo[0] != key or memo[1] != block:
            seed = int(numbers[0])
            seeds = [seed] * copies
            if drawn is not None:
                seeds = [int(s) if s >= 0 else seed for s in drawn.tolist()]
            # The block's array is reused, the copies' draws written into it
            # and scaled in place: a new array per block cost a batch a
            # third more time on its noise (benchmarks/RESULTS.md).
            draws = memo[2]
            if draws is None:
                draws = np.empty((NOISE_BLOCK, n * copies, self._size))
            memo[1] = None  # until the block is whole (a draw may raise)
            draws.flags.writeable = True
            for b, seed in enumerate(seeds):
                draws[:, b * n : (b + 1) * n] = self._draw(seed, block)
            draws *= np.tile(np.repeat(numbers[1:], 2), self._size // 4)
            draws.flags.writeable = False
            memo[:] = key, block, draws
        return memo[2][offset]

    def _draw(self, seed: int, block: int) -> np.ndarray:
        """One copy's standard normal draws of a block of samples,
        (NOISE_BLOCK, n, size): the ring's 12 per robot from the stream
        [seed, block] (their first ``size`` for fewer slots), more slots'
        from the stream [seed, block, 1], so that extra slots (a graph's, a
        repair's) leave the first two slots' numbers as the ring has them."""
        shape = (NOISE_BLOCK, self._count)
        draws = np.random.default_rng([seed, block]).standard_normal(
            (*shape, NOISE_SIZE)
        )
        if self._size > NOISE_SIZE:
            extra = np.random.default_rng([seed, block, 1]).standard_normal(
                (*shape, self._size - NOISE_SIZE)
            )
            draws = np.concatenate([draws, extra], axis=-1)
        # One slot (a graph of two robots): the ring's first 8.
        return draws[..., : self._size]


MeasurementNoise_ = _common.scalar_template(_MeasurementNoise)
MeasurementNoise = MeasurementNoise_[None]
