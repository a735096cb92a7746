"""The robots' drives: a point mass (eq. 1), or a differential drive whose
wheel torques realize a wanted force and heading torque (eqs. 44-48), and
the ground's no-slip reaction. No Drake here.
"""

import numpy as np

# The robot's dynamics: eq. 1, or the differential drive of eqs. 44-48.
DRIVES = ("point_mass", "differential_drive")


def wheel_torques(
    force, heading_torque, theta, *, wheel_radius, half_wheel_base, max_force=np.inf
):
    """Returns (tau_l, tau_r) (N m) realizing a wanted force and heading torque.

    Eq. 47 divides the x force by cos(theta); eq. 48 the y force by sin(theta).
    The map uses (47) where |cos theta| >= |sin theta| and (48) elsewhere, so
    the divisor is never below 1/sqrt(2). Only the force along the heading
    reaches the robot (eq. 45); ``max_force`` (N) saturates it.
    """
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    use_x = np.abs(cos_t) >= np.abs(sin_t)
    along = np.where(
        use_x,
        force[..., 0] / np.where(use_x, cos_t, 1.0),
        force[..., 1] / np.where(use_x, 1.0, sin_t),
    )
    along = np.clip(along, -max_force, max_force)
    turn = heading_torque / half_wheel_base
    half_r = 0.5 * wheel_radius
    return np.stack([half_r * (along + turn), half_r * (along - turn)], axis=-1)


def no_slip_force(mass, theta, velocity, omega, *, settling_rate=10.0):
    """Returns the ground's lateral reaction (..., 2), N, of wheels that roll
    without slipping sideways.

    The constraint keeps the velocity along the heading h = [cos theta,
    sin theta]: with v = q' . h and lateral speed w = q' . h_perp, the
    reaction m (omega v - k w) h_perp - m omega w h turns the velocity with
    the heading (the centripetal force m omega v) and, when w is not zero
    (a start with a sideways velocity, or integration drift), takes it to
    zero as exp(-k t) without changing v. ``settling_rate`` k is in 1/s.
    """
    # No dtype: AutoDiffXd and Expression pass through.
    mass = np.asarray(mass)[..., None]
    h = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    h_perp = np.stack([-h[..., 1], h[..., 0]], axis=-1)
    v = np.sum(velocity * h, axis=-1)[..., None]
    w = np.sum(velocity * h_perp, axis=-1)[..., None]
    omega = np.asarray(omega)[..., None]
    return mass * ((omega * v - settling_rate * w) * h_perp - omega * w * h)


def body_wrench(wheel_torque, theta, *, wheel_radius, half_wheel_base):
    """Returns (force (..., 2) N, heading torque (...) N m) of wheel torques.

    tau_q = [cos theta, sin theta] (tau_l + tau_r) / r (eq. 45),
    tau_theta = (R / r)(tau_l - tau_r) (eq. 46).
    """
    total = (wheel_torque[..., 0] + wheel_torque[..., 1]) / wheel_radius
    force = np.stack([np.cos(theta) * total, np.sin(theta) * total], axis=-1)
    torque = (
        half_wheel_base / wheel_radius * (wheel_torque[..., 0] - wheel_torque[..., 1])
    )
    return force, torque
