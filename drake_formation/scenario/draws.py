"""What one sample of a scenario's ``uncertainty`` section draws.

The Monte Carlo study (:mod:`drake_formation.montecarlo`) and the diagram's
random Context (:mod:`drake_formation.systems.uncertainty`) both draw through
:func:`draw_uncertainty`, so one generator seed gives one sample in both.
"""

import dataclasses

from drake_formation.scenario.schema import ControllerUncertainty, Uncertainty

# Drawn once per robot, in this order (then the 2 n initial position offsets
# between the inertia scales and the heading offsets; see draw_uncertainty).
PER_ROBOT_DRAWS = (
    "mass_scale",
    "rotational_inertia_scale",
    "initial_heading_offset_deg",
    "actuator_gain",
)
GAIN_DRAWS = tuple(f.name for f in dataclasses.fields(ControllerUncertainty))


def _draw(distribution, generator) -> float:
    if isinstance(distribution, int | float):
        return float(distribution)
    return float(distribution.Sample(generator))


def has_uncertainty(uncertainty: Uncertainty) -> bool:
    """Returns whether ``uncertainty`` draws anything: a field that is not
    its default number (a distribution, even a deterministic one, counts)."""
    nominal = Uncertainty()
    for field in dataclasses.fields(Uncertainty):
        if field.name == "controller":
            continue
        value = getattr(uncertainty, field.name)
        if not isinstance(value, int | float) or value != getattr(nominal, field.name):
            return True
    return any(getattr(uncertainty.controller, name) is not None for name in GAIN_DRAWS)


def draw_uncertainty(uncertainty: Uncertainty, count: int, generator) -> dict:
    """Returns one sample's draws from ``uncertainty`` for ``count`` robots,
    taken from ``generator`` (a ``pydrake.common.RandomGenerator``) in this
    order: per robot the mass scale, the rotational inertia scale, then the
    initial x and y offsets (m, robot after robot), then per robot the
    heading offset (deg) and the actuator gain, then each controller gain of
    ``uncertainty.controller`` that is set. Per-robot values are lists
    (``initial_position_offset`` has 2 ``count`` entries); gains, under
    ``"gains"``, a dict of the set ones."""

    def per_robot(distribution, size=count):
        return [_draw(distribution, generator) for _ in range(size)]

    out = {
        "mass_scale": per_robot(uncertainty.mass_scale),
        "rotational_inertia_scale": per_robot(uncertainty.rotational_inertia_scale),
        "initial_position_offset": per_robot(
            uncertainty.initial_position_offset, 2 * count
        ),
        "initial_heading_offset_deg": per_robot(uncertainty.initial_heading_offset_deg),
        "actuator_gain": per_robot(uncertainty.actuator_gain),
    }
    gains = {}
    for name in GAIN_DRAWS:
        distribution = getattr(uncertainty.controller, name)
        if distribution is not None:
            gains[name] = _draw(distribution, generator)
    out["gains"] = gains
    return out
