"""Pure functions of a differential-drive Result (Section V): the heading
controller's error and the wheel torques.

Both are computed from the logged arrays and the run's own scenario, so a
saved run (``Result.load``) gives the same values as a fresh one.
"""

import numpy as np

from drake_formation.analysis.metrics import error_norms, scenario_of
from drake_formation.model import components, drives


def heading_errors(result) -> np.ndarray:
    """Returns the heading controller's error, (T, n) in rad: wrap(theta^d -
    theta), the angle from the robot's heading to its desired heading.

    theta^d is atan2(e_y, e_x), toward the desired position (eq. 23), or
    with ``controller.heading_target: velocity`` the direction of the
    reference velocity c^{-1} u (eq. 10, ``steering.velocity_heading_law``). 0
    inside the controller's dead band (m for e, m/s for c^{-1} u), where the
    desired heading is the actual one; NaN for abandoned robots."""
    ctrl = scenario_of(result).controller
    if ctrl.heading_target == "velocity":
        toward = result.reference_velocity
        deadband = ctrl.heading_velocity_deadband
    else:
        toward, deadband = result.position_error, ctrl.heading_deadband
    error = components.wrap_angle(
        np.arctan2(toward[..., 1], toward[..., 0]) - result.theta
    )
    error = np.where(error_norms(toward) < deadband, 0.0, error)
    return np.where(result.active > 0, error, np.nan)


def wheel_torques(result) -> np.ndarray:
    """Returns the wheel torques (T, n, 2) [tau_l, tau_r] in N m that give
    the logged applied force (N) and heading torque (N m) (eqs. 47-48)."""
    robots = scenario_of(result).robots
    return drives.wheel_torques(
        result.force,
        result.heading_torque,
        result.theta,
        wheel_radius=robots.wheel_radius,
        half_wheel_base=robots.half_wheel_base,
    )


__all__ = ["heading_errors", "wheel_torques"]
