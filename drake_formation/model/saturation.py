"""Actuator limits: a force saturated at its norm, and how the integral w of
eq. 8 treats a clipped command (anti-windup, docs/equations.md section
11). No Drake here.
"""

import numpy as np

from drake_formation.model.components import inv, join, mv, ops_of, split

# How the integral w of eq. 8 treats a clipped command (integral_rate_terms).
ANTI_WINDUP = ("none", "conditional", "back_calculation")


def integral_rate_terms(
    s, commanded, applied, c, held, *, method, gain, K_r, beta, Lambda, limited=None
):
    """Returns (w', H') (pairs, m) for the integral w of eq. 8 and the part
    H of it held back, when the actuators deliver ``applied`` instead of
    ``commanded`` (pairs, N: the law's tau times the actuator gain, and
    that saturated), by ``method``:

    - ``conditional``: w' = 0 while integrating would push the clipped
      command further out, else w' = s + gain H. tau depends on w through
      K_r c^{-1} r, r containing Lambda beta w (eqs. 8, 10, 11), so w' moves
      tau by K_r Lambda beta c^{-1} w', outward where d . c^{-1} w' < 0 for
      d = applied - commanded (which points inward). While the force
      limit clips the command (``limited``, the command after the limit
      and before any filter, differs from ``commanded``), H is not
      returned: w' = 0 or s. (Returned at ``gain`` while clipped, H moved
      the command by h gain K_r Lambda beta c^{-1} H per sample, beyond
      zero and out at the limit on the other side: bang-bang against the
      limit, and w wound up in those steps.);
    - ``back_calculation``: w' = s + gain / (K_r Lambda beta) c d while
      clipped, which makes the clipped excess decay at ``gain`` (1/s)
      through w (at gain times the actuator gain g, which scales the
      command; no correction where K_r Lambda beta = 0: w is then not in
      the law), else w' = s + gain H.

    H' = s - w' in both, so that w + H integrates s: the ring's sum of
    w + H stays 0 (sum s_i = 0), and what was held back returns into w at
    ``gain`` once the command is back within the limit, so that sum w
    returns to 0 and the formation to no common offset (holding w alone
    leaves one: every robot ends at z_i = -beta mean(w)). Where nothing is clipped
    (d = 0) and H = 0, w' = s and H' = 0 exactly: the law of Theorem 1.
    Shapes as :func:`control_terms`' pairs; ``c`` a 4-tuple
    (docs/equations.md, section 11).
    """
    ops = ops_of(s[0])
    d = (applied[0] - commanded[0], applied[1] - commanded[1])
    release = (s[0] + gain * held[0], s[1] + gain * held[1])
    if method == "conditional":
        if limited is not None:
            saturated = (limited[0] - commanded[0]) ** 2 + (
                limited[1] - commanded[1]
            ) ** 2 > 0.0
            release = tuple(
                ops.where(saturated, s[k] + 0.0 * held[k], release[k]) for k in (0, 1)
            )
        c_inv_rate = mv(inv(c), release)
        outward = d[0] * c_inv_rate[0] + d[1] * c_inv_rate[1] < 0.0
        rate = tuple(ops.where(outward, 0.0 * r, r) for r in release)
    elif method == "back_calculation":
        scale = K_r * Lambda * beta
        factor = gain / ops.where(scale > 0.0, scale, 1.0) * (scale > 0.0)
        c_d = mv(c, d)
        clipped = d[0] * d[0] + d[1] * d[1] > 0.0
        rate = tuple(
            ops.where(clipped, s[k] + factor * c_d[k], release[k]) for k in (0, 1)
        )
    else:
        raise ValueError(
            f"anti_windup must be one of {ANTI_WINDUP[1:]}, got {method!r}"
        )
    return rate, (s[0] - rate[0], s[1] - rate[1])


def saturate_terms(force, limit):
    """:func:`saturate` by components: ``force`` a pair, ``limit`` a scalar."""
    ops = ops_of(force[0])
    norm = ops.sqrt(force[0] * force[0] + force[1] * force[1])
    scale = ops.minimum(1.0, limit / ops.where(norm > 0.0, norm, 1.0))
    return force[0] * scale, force[1] * scale


def saturate(force, limit):
    """Returns ``force`` (..., 2) scaled down to norm ``limit`` (...) where it
    is longer (actuator saturation keeps the direction); inf: no limit."""
    return join(saturate_terms(split(np.asarray(force, dtype=float)), limit))
