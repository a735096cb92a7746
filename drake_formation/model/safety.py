"""A collision-safety filter for point masses: the smallest change of the
commanded forces that keeps every pair of active robots at least a
distance apart (docs/equations.md, section 11.12).

For robots i, j with p = q_i - q_j and v = q_i' - q_j', the barrier
h = |p|^2 - D^2 (m^2) has h' = 2 p.v and h'' = 2 |v|^2 + 2 p.(a_i - a_j);
asking h'' + 2 lambda h' + lambda^2 h >= 0 (an exponential control barrier
function of relative degree two, both poles at -lambda) keeps h >= 0 from
any start with h >= 0 and h' >= -lambda h, and is linear in the forces
(a_i = F_i / m_i):

    2 p . (F_i / m_i - F_j / m_j) >= -2 |v|^2 - 4 lambda p.v - lambda^2 h.

:func:`safe_forces` returns the forces closest to the commanded ones (least
squares, N^2) that satisfy every pair's constraint and, where it can, each
robot's force limit, solved with Clarabel (shipped with Drake). Pure NumPy
and pydrake.solvers; the Drake system is systems/safety.py.
"""

import typing

import numpy as np

# Filter status of a sample (safe_forces).
UNCHANGED, ADJUSTED, LIMITS_RELAXED = 0, 1, 2

# The constraint's slack (m^2/s^2) below which a pair enters the first QP;
# pairs its solution breaks join the next.
NEAR = 1e-9
# Rounds of adding the pairs the last solution breaks, after which one QP
# takes every pair.
ROUNDS = 20


class Filtered(typing.NamedTuple):
    """forces (n, 2), N; status: UNCHANGED, ADJUSTED or LIMITS_RELAXED (the
    pair constraints could not all hold within the force limits, which were
    then dropped for this sample)."""

    forces: np.ndarray
    status: int


def pair_constraints(q, v, mass, movable, *, min_distance, gain):
    """Returns (i, j, a, b) of every pair i < j of robots of which at least
    one is ``movable`` (a robot that is not, such as an abandoned one or a
    dead actuator, is still an obstacle): the constraint
    a . (F_i / m_i - F_j / m_j) >= b of the module docstring, a (pairs, 2)
    in m and b (pairs,) in m^2/s^2, for positions q and velocities v
    (n, 2), masses (n,) kg, ``min_distance`` D (m) and ``gain`` lambda
    (1/s)."""
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    movable = np.asarray(movable) > 0
    i, j = np.triu_indices(len(q), k=1)
    keep = movable[i] | movable[j]
    i, j = i[keep], j[keep]
    p, dv = q[i] - q[j], v[i] - v[j]
    h = np.sum(p * p, axis=1) - min_distance**2
    h_dot = 2.0 * np.sum(p * dv, axis=1)
    b = -2.0 * np.sum(dv * dv, axis=1) - 2.0 * gain * h_dot - gain**2 * h
    return i, j, 2.0 * p, b


def slack(forces, mass, i, j, a, b):
    """Returns a . (F_i / m_i - F_j / m_j) - b per pair (>= 0: satisfied)."""
    acceleration = np.asarray(forces, dtype=float) / np.asarray(mass)[:, None]
    return np.sum(a * (acceleration[i] - acceleration[j]), axis=1) - b


def safe_forces(
    q, v, forces, mass, movable, *, min_distance, gain, max_force=None
) -> Filtered:
    """Returns the forces (n, 2), N, closest to ``forces`` in least squares
    such that every pair with a ``movable`` robot satisfies its barrier
    constraint (:func:`pair_constraints`) and each movable robot
    |F_i| <= max_force_i ((n,) N, inf or None: none); the others keep their
    forces (constants in their pairs' constraints). The commanded forces are
    returned as they are where they already satisfy every constraint
    (status UNCHANGED)."""
    forces = np.asarray(forces, dtype=float)
    mass = np.asarray(mass, dtype=float)
    n = len(forces)
    limit = np.full(n, np.inf) if max_force is None else np.asarray(max_force)
    i, j, a, b = pair_constraints(
        q, v, mass, movable, min_distance=min_distance, gain=gain
    )
    if not len(i) or np.all(slack(forces, mass, i, j, a, b) >= 0.0):
        return Filtered(forces, UNCHANGED)
    # Only a sample that needs a QP needs Drake's solvers.
    from pydrake.solvers import ClarabelSolver, MathematicalProgram

    moving = np.flatnonzero(np.asarray(movable) > 0)
    column = dict(zip(moving.tolist(), range(len(moving)), strict=True))
    solver = ClarabelSolver()

    def solve(pairs, limited):
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(2 * len(moving), "F")
        prog.AddQuadraticErrorCost(np.eye(len(x)), forces[moving].ravel(), x)
        rows = np.zeros((len(pairs), len(x)))
        lower = b[pairs].copy()
        for row, k in enumerate(pairs):
            for robot, sign in ((i[k], 1.0), (j[k], -1.0)):
                term = sign * a[k] / mass[robot]
                if robot in column:
                    c = column[robot]
                    rows[row, 2 * c : 2 * c + 2] += term
                else:  # a fixed force: a known part of the left side
                    lower[row] -= term @ forces[robot]
        prog.AddLinearConstraint(rows, lower, np.full(len(pairs), np.inf), x)
        if limited:
            for k, robot in enumerate(moving):
                if np.isfinite(limit[robot]):
                    # (limit, F_x, F_y) in the Lorentz cone: |F| <= limit.
                    prog.AddLorentzConeConstraint(
                        np.vstack([np.zeros(2), np.eye(2)]),
                        np.array([limit[robot], 0.0, 0.0]),
                        x[2 * k : 2 * k + 2],
                    )
        result = solver.Solve(prog)
        if not result.is_success():
            return None
        out = forces.copy()
        out[moving] = result.GetSolution(x).reshape(-1, 2)
        return out

    limited = bool(np.any(np.isfinite(limit[moving])))
    status = ADJUSTED
    pairs = np.flatnonzero(slack(forces, mass, i, j, a, b) < NEAR)
    for round_ in range(ROUNDS + 1):
        if round_ == ROUNDS:
            pairs = np.arange(len(i))  # the last round takes every pair
        out = solve(pairs, limited)
        if out is None and limited:
            limited, status = False, LIMITS_RELAXED
            out = solve(pairs, limited)
        if out is None:
            raise RuntimeError(
                f"safety filter: Clarabel found no forces for {len(pairs)} "
                "pair constraints (robots that cannot move hemming one in?)"
            )
        # Pairs the solution breaks (beyond the solver's tolerance) join.
        broken = np.flatnonzero(slack(out, mass, i, j, a, b) < -1e-6 * (1 + abs(b)))
        broken = np.setdiff1d(broken, pairs)
        if not len(broken):
            break
        pairs = np.union1d(pairs, broken)
    return Filtered(out, status)
