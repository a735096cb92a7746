"""Measurement noise on what each robot reads of itself and its neighbours."""

import numpy as np

from drake_formation.systems import _common

# Each robot's noise vector: own position (2, m) and velocity (2, m/s), then
# those it reads of robot i-1, then of robot i+1.
NOISE_SIZE = 12
SELF, PREV, NEXT = slice(0, 4), slice(4, 8), slice(8, 12)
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

    ``noise_i`` (12) is what robot i adds to its own position and velocity
    and to those of robots i-1 and i+1 when it reads them at the sample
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
    ):
        self._count, self._period, self._seed = count, period, int(seed)
        self._copies = int(copies)
        scale = np.array([position_noise] * 2 + [velocity_noise] * 2)
        self._scale = np.tile(scale, 3)
        self._silent = not np.any(self._scale > 0)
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

            self._ports = [zeros(NOISE_SIZE, f"noise_{i}") for i in range(count)]
            self._fleet_port = zeros(NOISE_SIZE * count * copies, "fleet_noise")
            return
        # [seed, block index, its draws]
        self._memo = _common.declare_memo(self, lambda: [None, None, None])
        prerequisites = {self.time_ticket()}
        self._seed_port = None
        if drawn:
            self._seed_port = self.DeclareVectorInputPort("sample_seed", copies)
            prerequisites.add(self._seed_port.ticket())
        self._ports = [
            self.DeclareVectorOutputPort(
                f"noise_{i}",
                NOISE_SIZE,
                lambda context, output, i=i: output.SetFromVector(
                    self.noise(_common.time(context), context)[i]
                ),
                prerequisites_of_calc=prerequisites,
            )
            for i in range(count)
        ]
        self._fleet_port = self.DeclareVectorOutputPort(
            "fleet_noise",
            NOISE_SIZE * count * copies,
            lambda context, output: output.SetFromVector(
                self.noise(_common.time(context), context).ravel()
            ),
            prerequisites_of_calc=prerequisites,
        )

    def get_noise_output_port(self, robot: int):
        return self._ports[robot]

    def get_fleet_noise_output_port(self):
        return self._fleet_port

    def get_sample_seed_input_port(self):
        """The ``sample_seed`` input, or None (not ``drawn``, or silent)."""
        return getattr(self, "_seed_port", None)

    def noise(self, t: float, context=None) -> np.ndarray:
        """Returns (B n, 12): every robot's reading noise at the sample of
        t, copy after copy, through the memo of ``context`` (this system's
        Context) if given; without one, every call draws the whole
        NOISE_BLOCK of samples that holds t (the stream is drawn a block at
        a time)."""
        if self._silent:
            return np.zeros((self._count * self._copies, NOISE_SIZE))
        k = int(np.floor(t / self._period + 1e-9))
        block, offset = divmod(k, NOISE_BLOCK)
        seeds = (self._seed,) * self._copies
        if context is not None and self._seed_port is not None:
            drawn = _common.as_float(self._seed_port.Eval(context))
            seeds = tuple(int(s) if s >= 0 else self._seed for s in drawn)
        memo = [None] * 3 if context is None else self._memo.Eval(context)
        if memo[0] != seeds or memo[1] != block:
            draws = np.concatenate(
                [
                    np.random.default_rng([seed, block]).standard_normal(
                        (NOISE_BLOCK, self._count, NOISE_SIZE)
                    )
                    for seed in seeds
                ],
                axis=1,
            )
            draws *= self._scale
            draws.flags.writeable = False
            memo[:] = seeds, block, draws
        return memo[2][offset]


MeasurementNoise_ = _common.scalar_template(_MeasurementNoise)
MeasurementNoise = MeasurementNoise_[None]
