"""Pure functions of a Result: error norms, peaks, RMS values, settling.

Position errors e_i = q_i^d - q_i (per robot) and synchronization errors
eps = c_i e_i - c_j e_j (eq. 7, per edge (i, j) of the graph; the ring's
edge i joins robots i and i+1) are both in metres, whichever the
coupling: ``inverse_shape``'s c_i = A_i^{-1} is dimensionless and
``curve_frame``'s is orthonormal (docs/equations.md, section 2).
"""

import numpy as np


def scenario_of(result):
    """Returns the resolved :class:`~drake_formation.scenario.Scenario` a
    Result was simulated from (parsed from its ``scenario`` YAML text)."""
    # Imported here: the other functions need only NumPy, not Drake.
    from drake_formation.scenario import load_scenario

    return load_scenario(data=result.scenario)


def error_norms(errors) -> np.ndarray:
    """Returns |x| over the last axis: (T, n, 2) errors in m -> (T, n) in m."""
    return np.linalg.norm(errors, axis=-1)


def peak(errors, active=None) -> float:
    """Returns the largest |x| (m) over all times and (active) robots."""
    norms = error_norms(errors)
    if active is not None:
        norms = np.where(np.asarray(active) > 0, norms, 0.0)
    return float(np.max(norms))


def rms(errors, active=None) -> float:
    """Returns the root mean square of |x| (m) over times and (active)
    robots."""
    norms2 = np.sum(np.asarray(errors) ** 2, axis=-1)
    if active is None:
        return float(np.sqrt(np.mean(norms2)))
    weight = (np.asarray(active) > 0).astype(float)
    return float(np.sqrt(np.sum(norms2 * weight) / max(np.sum(weight), 1.0)))


def settling_time(t, errors, band: float, active=None) -> float:
    """Returns the first time (s) after which every (active) robot's |x|
    stays within ``band`` (m); nan if it never does."""
    norms = error_norms(errors)
    if active is not None:
        norms = np.where(np.asarray(active) > 0, norms, 0.0)
    outside = np.max(norms, axis=-1) > band
    if not np.any(outside):
        return float(t[0])
    last = int(np.nonzero(outside)[0][-1])
    return float(t[last + 1]) if last + 1 < len(t) else float("nan")


def summary(result) -> dict:
    """Returns the headline figures of a run (m for errors, s for times).

    Position errors are q_d - q; synchronization errors are eps (eq. 7),
    also in m. Abandoned robots (and the sync errors of the edges they are
    the first robot of) are left out from their abandonment on.
    """
    active, linked = result.active, result.sync_active()
    return {
        "max_position_error": peak(result.position_error, active),
        "final_position_error": peak(result.position_error[-1:], active[-1:]),
        "rms_position_error": rms(result.position_error, active),
        "max_sync_error": peak(result.sync_error, linked),
        "final_sync_error": peak(result.sync_error[-1:], linked[-1:]),
        "rms_sync_error": rms(result.sync_error, linked),
        "theorem1_margin": float(np.min(result.theorem1_margin)),
        "duration": float(result.t[-1]),
    }


def format_summary(figures: dict) -> str:
    """Returns a short human-readable table of :func:`summary`'s figures."""
    return "\n".join(
        [
            f"{'':24}{'max':>12}{'rms':>12}{'final':>12}",
            f"{'position error (m)':24}{figures['max_position_error']:12.4e}"
            f"{figures['rms_position_error']:12.4e}"
            f"{figures['final_position_error']:12.4e}",
            f"{'sync error (m)':24}{figures['max_sync_error']:12.4e}"
            f"{figures['rms_sync_error']:12.4e}{figures['final_sync_error']:12.4e}",
            f"Theorem 1 margin min eig(K_r - M (c^-1)' c) = "
            f"{figures['theorem1_margin']:.4g} N s/m"
            + ("" if figures["theorem1_margin"] >= 0 else "  (< 0: not guaranteed)"),
        ]
    )


def min_distance(q, active=None) -> float:
    """Returns the smallest distance (m) between any two (active) robots
    over all times; q is (T, n, 2)."""
    q = np.asarray(q)
    return float(
        _min_distances(q[None], None if active is None else np.asarray(active)[None])[0]
    )


def _min_distances(q, active) -> np.ndarray:
    """(B,) smallest distances (m) of B samples' robots q (B, T, n, 2)
    (active: (B, T, n) or None)."""
    # The square root of the smallest square is the smallest distance, to
    # the last bit.
    return np.sqrt(_closest_squares(q, active).min(axis=1, initial=np.inf))


def _closest_squares(q, active) -> np.ndarray:
    """(B, T) smallest squared distance (m^2) between two (active) robots of
    B samples q (B, T, n, 2) at each time (inf: fewer than two)."""
    n = q.shape[2]
    out = np.full(q.shape[:2], np.inf)
    if n < 2:
        return out

    # Robots first, (n, B T): robot k against every later robot is then
    # rows minus a row and their smallest a minimum of rows, the same
    # differences to the last bit as gathers of the pairs, and faster than
    # slices along the robots' axis.
    def rows(a):
        return np.ascontiguousarray(np.moveaxis(a, 2, 0).reshape(n, -1))

    x, y = rows(q[..., 0]), rows(q[..., 1])
    on = None if active is None or np.all(active > 0) else rows(active > 0)
    closest = out.reshape(-1)
    for k in range(n - 1):
        dx, dy = x[k] - x[k + 1 :], y[k] - y[k + 1 :]
        d2 = dx * dx + dy * dy
        if on is not None:
            d2 = np.where(on[k] & on[k + 1 :], d2, np.inf)
        np.minimum(closest, d2.min(axis=0), out=closest)
    return out


def closest_distances(q, active=None) -> np.ndarray:
    """Returns (T,) the smallest distance (m) between two (active) robots of
    q (T, n, 2) at each time (inf: fewer than two)."""
    q = np.asarray(q)
    active = None if active is None else np.asarray(active)[None]
    return np.sqrt(_closest_squares(q[None], active)[0])


def largest_errors(errors, active) -> np.ndarray:
    """Returns (T,) the largest |x| (m) of errors (T, k, 2) over the
    entries ``active`` (T, k) marks at each time (0 if none)."""
    norms = np.where(np.asarray(active) > 0, error_norms(errors), 0.0)
    return norms.max(axis=1, initial=0.0)


def time_below(t, q, radius: float, active=None) -> float:
    """Returns how long (s) some two (active) robots were closer than
    ``radius`` (m): the log periods (t (T,), s) that begin at a sample of
    q (T, n, 2) at which they were."""
    q = np.asarray(q)
    closest = _closest_squares(
        q[None], None if active is None else np.asarray(active)[None]
    )[0]
    below = np.sqrt(closest[:-1]) < radius
    if len(t) < 2:
        return 0.0
    return float(np.count_nonzero(below) * (t[1] - t[0]))


def safety_activity(result) -> dict:
    """Returns the safety filter's activity in a run: how long it changed
    the commands (s), how long it had to drop the force limits (s), and its
    largest change of a force (N); zeros without a filter. A sample's
    status holds over the log period that begins at it."""
    period = float(result.t[1] - result.t[0]) if len(result.t) > 1 else 0.0
    change = np.linalg.norm(result.safety_correction, axis=-1)
    status = np.asarray(result.safety_status)[:-1]
    return {
        "safety_active_time": float(np.count_nonzero(status > 0)) * period,
        "safety_relaxed_time": float(np.count_nonzero(status > 1)) * period,
        "max_safety_correction": float(change.max(initial=0.0)),
    }


def sample_metrics(result, band: float) -> dict:
    """Returns one Monte Carlo sample's figures: max, RMS and final position
    and sync errors, the settling time of the position error within
    ``band`` (m; nan if it never settles), the minimum distance between
    robots (m), and whether it converged (final errors within ``band``)."""
    (figures,) = batch_metrics(
        result.t,
        result.q[None],
        result.position_error[None],
        result.sync_error[None],
        result.active[None],
        [np.min(result.theorem1_margin)],
        band,
        sync_active=result.sync_active()[None],
    )
    return figures


def batch_metrics(
    t,
    q,
    position_error,
    sync_error,
    active,
    theorem1_margin,
    band: float,
    sync_active=None,
) -> list[dict]:
    """Returns :func:`sample_metrics` of B samples logged at the same times
    t (T,), s: positions q and position errors q_d - q, each (B, T, n, 2) in
    m, and sync errors eps (eq. 7), (B, T, m, 2) per edge; active (B, T, n)
    (1: active) and ``sync_active`` (B, T, m), whether each sync error
    counts (None: ``active``, the ring's); the smallest Theorem 1 margin of
    each, (B,) in N s/m. Abandoned robots are left out from their
    abandonment on, as in :func:`summary`."""
    t = np.asarray(t)
    on = np.asarray(active) > 0
    columns = {}
    masks = (("position", position_error, on),)
    linked = on if sync_active is None else np.asarray(sync_active) > 0
    masks += (("sync", sync_error, linked),)
    for name, errors, mask in masks:
        weight = mask.astype(float)
        count = np.maximum(np.sum(weight, axis=(1, 2)), 1.0)
        errors = np.asarray(errors)
        # By components: the same sums to the last bit as np.sum over the
        # axis of 2, and much faster.
        squares = errors[..., 0] ** 2 + errors[..., 1] ** 2
        norms = np.where(mask, np.sqrt(squares), 0.0)
        columns[f"max_{name}_error"] = np.max(norms, axis=(1, 2))
        columns[f"final_{name}_error"] = np.max(norms[:, -1], axis=1)
        columns[f"rms_{name}_error"] = np.sqrt(
            np.sum(squares * weight, axis=(1, 2)) / count
        )
        if name == "position":
            outside = np.max(norms, axis=2) > band  # (B, T)
    columns["theorem1_margin"] = np.asarray(theorem1_margin, dtype=float)
    columns["min_distance"] = _min_distances(np.asarray(q), on)
    rows = []
    for b in range(len(columns["min_distance"])):
        figures = {name: float(value[b]) for name, value in columns.items()}
        late = np.flatnonzero(outside[b])
        if not len(late):
            figures["settling_time"] = float(t[0])
        else:
            last = int(late[-1]) + 1
            figures["settling_time"] = float(t[last]) if last < len(t) else np.nan
        figures["converged"] = bool(
            figures["final_position_error"] <= band
            and figures["final_sync_error"] <= band
        )
        rows.append(figures)
    return rows
