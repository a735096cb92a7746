"""Layouts of the vectors that flow between the systems (no Drake here).

A robot's ``state`` (6): position q = [x, y] (m), heading theta (rad),
velocity q' (m/s), heading rate omega (rad/s).

A robot's ``reference`` (20), from the planner: desired q^d, q^d', q^d''
(m, m/s, m/s^2), coupling c, c', c'' (row-major 2x2 each), ``active`` (1, or 0
once the robot is abandoned and virtual) and ``actuator_gain`` (the factor a
fault puts on its force and heading torque; 0 once abandoned).

A robot's ``draws`` (DRAW_SIZE, 13), from the uncertainty source: what a
random Context drew for it: its true mass and rotational inertia as
multiples of the scenario's, its initial x and y (m) and heading (deg)
offsets, its actuator gain, then its controller gains beta, Lambda, K_eps,
K_r, k_p, k_v, adaptation_gain (the GAIN_DRAWS of drake_formation.scenario;
NaN: not drawn, the Context parameter holds). The default Context holds
NOMINAL_DRAWS.
"""

from drake_formation.scenario.draws import GAIN_DRAWS

STATE_SIZE = 6
POSITION = slice(0, 2)
HEADING = 2
VELOCITY = slice(3, 5)
HEADING_RATE = 5

REFERENCE_SIZE = 20
Q_DESIRED = slice(0, 2)
V_DESIRED = slice(2, 4)
A_DESIRED = slice(4, 6)
COUPLING = slice(6, 10)
COUPLING_DOT = slice(10, 14)
COUPLING_DDOT = slice(14, 18)
ACTIVE = 18
ACTUATOR_GAIN = 19

WRENCH_SIZE = 3  # applied force (2, N) and heading torque (1, N m)

MASS_SCALE = 0
INERTIA_SCALE = 1
INITIAL_OFFSET = slice(2, 5)  # x, y (m), heading (deg)
DRAWN_GAIN = 5
DRAWN_GAINS = slice(6, 6 + len(GAIN_DRAWS))
DRAW_SIZE = DRAWN_GAINS.stop
NOMINAL_DRAWS = (1.0, 1.0, 0.0, 0.0, 0.0, 1.0) + (float("nan"),) * len(GAIN_DRAWS)
