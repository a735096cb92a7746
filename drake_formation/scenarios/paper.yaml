# The simulations of Section IV of Sun, Wang, Shang and Feng, "A
# Synchronization Approach to Trajectory Tracking of Multiple Mobile Robots
# While Maintaining Time-Varying Formations", IEEE T-RO 25(5), 2009: twenty
# point-mass robots on an ellipse that turns into a rounded rectangle,
# synchronous (Fig. 5) and non-synchronous (Fig. 6) control.
#
# Values the paper gives are marked "paper"; every other value is our choice,
# and the comment says why. Robot indices are zero-based (the paper counts
# from 1). Units: m, kg, s, deg.
#
# Root keys beginning with an underscore are private: they hold the shared
# parts (YAML anchors) and are not scenarios.

_paper: &paper
  duration: 10.0                  # s; the paper's figures span 10 s
  robots: &paper_robots
    count: 20                     # paper
    drive: point_mass             # paper: eq. (1)
    # paper: M_i = diag(0.5 + 0.075 i, 0.5 + 0.075 i), i = 1..20 (kg)
    mass: [0.575, 0.65, 0.725, 0.8, 0.875, 0.95, 1.025, 1.1, 1.175, 1.25,
           1.325, 1.4, 1.475, 1.55, 1.625, 1.7, 1.775, 1.85, 1.925, 2.0]
    # Not given; the heading does not move a point mass, so any value will do.
    rotational_inertia: 0.1       # kg m^2
    initial_position: []          # paper: all start on the ellipse (m0 = 1)
    initial_heading_deg: 0.0      # not given; irrelevant for a point mass
  formation:
    # The paper gives no radii; we chose a = 2 m, b = 1 m, held fixed as the
    # paper says.
    a: {initial: 2.0}
    b: {initial: 1.0}
    # paper: m from 1 to 1/8 by eq. (35), x0 + (xf - x0)(1 - exp(-t)).
    m: {initial: 1.0, final: 0.125, profile: exponential, rate: 1.0}
    # The paper gives no angles, only that they avoid the axes. The default,
    # 360 (i + 0.5) / 20 = 9, 27, ..., 351 deg, keeps every robot 9 deg off
    # the axes and spaces them evenly.
    phase_deg: []
    center_x: {initial: 0.0}      # not given; the origin
    center_y: {initial: 0.0}      # not given; the origin
    coupling: inverse_shape       # paper: c_i = A_i^-1, eq. (37)
    axis_tolerance_deg: 1.0       # our margin; the robots stay 9 deg away
  controller: &paper_controller
    mode: sampled                 # paper: a digital controller
    period: 0.005                 # paper: sampling period 0.005 s
    topology: ring                # paper: neighbours i - 1 and i + 1 mod n
    Lambda: 35.0                  # paper
    K_r: 120.0                    # paper
    # Heading gains: given only for the experiments (k_p = k_v = 10); unused
    # by the translation of a point mass.
    k_p: 10.0
    k_v: 10.0
    heading_deadband: 0.001       # m; our choice (eq. 23 is undefined at e = 0)
    adaptation_gain: 0.0          # paper: known inertia in Section IV
    initial_mass_estimate: []     # unused without adaptation
  planner:
    faults: []
    abandon: []
  # RK2 with fixed steps of controller.period (the sampled-mode default):
  # exact for a point mass under a held command.
  simulator_config: {}
  log_period: 0.005               # s; one sample per control period
  random_seed: 0

paper_sync:
  <<: *paper
  description: "Section IV, Fig. 5: 20 point masses, ellipse to rounded rectangle, synchronous control"
  controller:
    <<: *paper_controller
    beta: 15.0                    # paper
    K_eps: 10.0                   # paper

paper_nonsync:
  <<: *paper
  description: "Section IV, Fig. 6: paper_sync without synchronization (beta = K_eps = 0)"
  controller:
    <<: *paper_controller
    beta: 0.0                     # paper: the non-synchronous baseline
    K_eps: 0.0                    # paper: the non-synchronous baseline

# A Monte Carlo study of paper_sync (drake-formation montecarlo paper_study;
# notebook 05): the paper has none, so every value is our choice. Each
# robot's true mass is its nominal one times a factor from 0.8 to 1.2 (the
# controller keeps the nominal masses), and every position and velocity a
# controller reads carries Gaussian noise of 10 um and 0.1 mm/s. A plain
# simulation runs the nominal paper_sync with that noise; a study draws the
# masses and the noise stream per sample.
paper_study:
  <<: *paper
  description: "paper_sync with drawn masses (x 0.8 to 1.2) and measurement noise, for Monte Carlo studies"
  controller:
    <<: *paper_controller
    beta: 15.0                    # paper
    K_eps: 10.0                   # paper
  measurement:
    position_noise: 1.0e-5        # m
    velocity_noise: 1.0e-4        # m/s
  uncertainty:
    mass_scale: !Uniform {min: 0.8, max: 1.2}

# Remark 3 and Fig. 7: paper_sync in which robot 18 (index 17) "was found to
# lag much behind its desired trajectory soon after the task started" and is
# abandoned at 0.75 s; from then on the others treat it as a virtual robot
# with zero position error.
#
# The paper does not say how the robot fails. We model it as an actuator
# fault at 0.05 s ("soon after the start"; our choice) that leaves none of
# the commanded force (actuator_gain 0): the robot coasts on at the velocity
# it had at 0.05 s, falls behind, and the synchronization makes every other
# robot wait for it. A partial fault is not enough with these gains: at
# actuator_gain 0.1 (also 0.05) the K_r = 120 loop makes up for the lost
# force, robot 17 stays within 0.5 mm (2.7 mm at 0.05) of its point and the
# others do not notice (peak errors as in paper_sync); at 0.01 robot 17 lags
# by 17 mm but its neighbours' errors already peak and fall before 0.75 s.
# With 0 (measured, 10-s run): every other robot's error grows 4x to 97x from
# 0.3 s to 0.75 s, to between 0.7 mm and 71 mm at 0.75 s (robot 17: 0.10 m);
# after the abandonment they converge (largest active error 17 mm at 1 s,
# 8 mm at 2 s, 0.45 mm at 10 s). The tail is slow because the integral terms
# w_i that built up while the others waited unwind through the ring, now
# opened at the virtual robot.
paper_malfunction:
  <<: *paper
  description: "Fig. 7: robot 17 loses its actuators at 0.05 s and is abandoned at 0.75 s"
  controller:
    <<: *paper_controller
    beta: 15.0                    # paper (synchronous control)
    K_eps: 10.0                   # paper (synchronous control)
  planner: &malfunction_planner
    faults:
      # Our choice: robot 17 loses all actuation at 0.05 s.
      - {robot: 17, time: 0.05, actuator_gain: 0.0}
    abandon:
      - {robot: 17, time: 0.75}   # paper: abandoned at 0.75 s

# Beyond the paper, on the paper's run (docs/equations.md section 11; the
# notebook 08_beyond_the_paper; `drake-formation figures --only beyond_*`).
# Under a 5-N force limit (robots.max_force) the synchronous law's integral
# winds up (section 11.11): the paper's law, its non-synchronous baseline
# and the law with conditional anti-windup, 5 s each.
saturated:
  <<: *paper
  description: "paper_sync under a 5-N force limit: the synchronous integral winds up (7 m off after 5 s)"
  duration: 5.0
  robots: &saturated_robots
    <<: *paper_robots
    max_force: 5.0                # N
  controller:
    <<: *paper_controller
    beta: 15.0
    K_eps: 10.0

saturated_nonsync:
  <<: *paper
  description: "paper_nonsync under a 5-N force limit: converges (no integral to wind up)"
  duration: 5.0
  robots: *saturated_robots
  controller:
    <<: *paper_controller
    beta: 0.0
    K_eps: 0.0

saturated_anti_windup:
  <<: *paper
  description: "saturated with conditional anti-windup (controller.anti_windup): converges"
  duration: 5.0
  robots: *saturated_robots
  controller:
    <<: *paper_controller
    beta: 15.0
    K_eps: 10.0
    anti_windup: conditional      # section 11.11
    anti_windup_gain: 10.0        # 1/s

# paper_sync on its ring with four chords (section 11.13): robots 0-10,
# 5-15, 3-12 and 4-8 also read each other.
chords:
  <<: *paper
  description: "paper_sync on the ring with four chords (controller.topology: graph)"
  controller:
    <<: *paper_controller
    beta: 15.0
    K_eps: 10.0
    topology: graph
    edges: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7, 8],
            [8, 9], [9, 10], [10, 11], [11, 12], [12, 13], [13, 14], [14, 15],
            [15, 16], [16, 17], [17, 18], [18, 19], [19, 0],
            [0, 10], [5, 15], [3, 12], [4, 8]]

# paper_malfunction with the ring repaired around robot 17 (section 11.14):
# robots 16 and 18 link to each other at 0.75 s instead of keeping 17 as a
# virtual robot.
malfunction_repaired:
  <<: *paper
  description: "paper_malfunction with planner.repair: robots 16 and 18 link at 0.75 s"
  controller:
    <<: *paper_controller
    beta: 15.0
    K_eps: 10.0
  planner:
    <<: *malfunction_planner
    repair: true
