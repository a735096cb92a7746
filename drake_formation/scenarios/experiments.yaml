# The experiments of Section V of Sun, Wang, Shang and Feng, "A
# Synchronization Approach to Trajectory Tracking of Multiple Mobile Robots
# While Maintaining Time-Varying Formations", IEEE T-RO 25(5), 2009, in
# simulation: three Pioneer 3-DX differential-drive robots on a rotating,
# growing equilateral triangle (Case 1, Figs. 9-13; synchronous and
# non-synchronous) and spreading onto parts of growing ellipses with unknown
# inertia (Case 2, Figs. 15-16).
#
# Values the paper gives are marked "paper"; every other value is our choice,
# and the comment says why. Robot indices are zero-based (the paper counts
# from 1). Units: m, kg, s, deg.
#
# Root keys beginning with an underscore are private: they hold the shared
# parts (YAML anchors) and are not scenarios.
#
# Caution, measured with these files: with the paper's heading gains and its
# 200-ms sampling, k_v h = 2, the sampled heading loop (eq. 23) is on its
# stability limit: inside the dead band its torque I k_v (0 - omega), held
# for h, maps the turn rate omega to -omega at every sample, undamped. After
# the transient the robots keep turning back and forth between samples (at
# the samples the heading is constant): at 30 s of paper_triangle
# |omega| = 139, 22, 27 rad/s (a swing of up to 6.9 rad within a sample),
# in paper_ellipse_adaptive up to 2.9e4 rad/s, where the zero initial mass
# estimate makes q'' = force / M hat, and so the heading's feed-forward,
# huge at first. This dominates the wheel torques (Fig. 13). The position
# errors converge nevertheless, but not with a better-damped heading: with
# k_v = 5, 6 or 8 (k_p = 10) the robots of paper_triangle and
# paper_triangle_nonsync run away (errors of 1e5 to 1e8 m at 30 s), with
# k_v = 9 those of the non-synchronous run do, and in continuous mode both
# end 88 to 99 m off.

_p3dx: &p3dx
  count: 3                        # paper
  drive: differential_drive       # paper: wheel torques, eqs. (44)-(48)
  # paper: "the inertia of each robot was estimated as 1.8 kg m^2", used as
  # the translational M_i = 1.8 I (the paper's only inertia; eq. 1).
  mass: 1.8
  # Not given. A uniform box of mass 1.8 kg on the P3-DX footprint
  # (0.455 m x 0.381 m): 1.8 (0.455^2 + 0.381^2) / 12 = 0.053 kg m^2. The
  # heading law (23) is a computed torque with this same I, so the heading
  # motion does not depend on it; it only scales the heading torque and hence
  # the wheel torques of Fig. 13.
  rotational_inertia: 0.053       # kg m^2
  wheel_radius: 0.0975            # m; a P3-DX wheel (package default)
  half_wheel_base: 0.165          # m; a P3-DX (package default)

# The experiments' digital controller, shared by both cases.
_experiment_controller: &experiment_controller
  mode: sampled                   # paper: a digital controller
  period: 0.2                     # paper: sampling period 200 ms
  topology: ring                  # paper: neighbours i - 1 and i + 1 mod 3
  k_p: 10.0                       # paper: K_p = diag(10, 10)
  k_v: 10.0                       # paper: K_v = diag(10, 10)
  # Our choice (eq. 23 is undefined at e = 0), the package default.
  heading_deadband: 0.001         # m

# The plant is continuous; the wheel map (47)-(48) turns the held force into
# wheel torques through the current heading, so the translation between
# samples depends on the turning heading and RK2 at the 0.2-s sample is far
# from exact (measured: peak position error 4.1 m instead of 1.0 m). Fixed
# RK2 steps of 2 ms (100 per sample) agree with error-controlled RK3 at
# accuracy 1e-8 to 1 mm in the peak errors.
_experiment_simulator: &experiment_simulator
  integration_scheme: runge_kutta2
  max_step_size: 0.001            # s
  use_error_control: false

# Case 1 (Section V-A): the triangle. Robot i sits at angle phi_i(t) on the
# triangle's circumcircle of radius R(t) (eq. 38: a = b = R, m = 1).
_triangle: &triangle
  # s; the formation has settled by then (R(20 s) = 4.8 m to 1e-7), and the
  # errors are inside 5 cm after about 7 s.
  duration: 30.0
  robots:
    <<: *p3dx
    # The paper does not give the start. Robots start at rest on their
    # vertices of the initial triangle (R = 2.4 m, angles 30, 150, 270 deg),
    # facing along the circle (the desired direction of travel, counter-
    # clockwise: phi_i + 90 deg), except that robot 0 is 10 cm outside its
    # vertex (radially, along 30 deg), as if placed by hand.
    #
    # Why the offset: from the exactly symmetric start (every robot on its
    # vertex, tangent heading) every c_i e_i would be equal under a wheel map
    # that delivered the projection of the force on the heading, so eps = 0
    # and the comparison with non-synchronous control is empty; eqs. (47)-(48)
    # break the 120-deg symmetry and give eps of 0.6 m (sync) against 0.45 m
    # (non-sync). The run is very sensitive to the start (the heading loop
    # is on its stability limit; see the caution above): over 40
    # random starts (headings +-15 deg, positions +-0.15 m about this one)
    # synchronous control cut the RMS synchronization error by a median 37 %
    # (in 85 % of the starts) and the peak one by 33 % (72 %), with about the
    # same position errors. This start is one whose ratios are near those
    # medians: 0.65 (peak position), 0.89 (RMS position), 0.51 (peak eps),
    # 0.58 (RMS eps), sync over non-sync.
    initial_position:
      - [2.165, 1.25]             # 2.5 m along 30 deg (the vertex is at 2.4 m)
      - [-2.078461, 1.2]          # the vertex at 150 deg
      - [0.0, -2.4]               # the vertex at 270 deg
    initial_heading_deg: [120.0, 240.0, 0.0]
  formation:
    # paper: R(t) = R0 + (Rf - R0) t / (t + exp(1 - t)), eq. (39),
    # R0 = 2.4 m, Rf = 4.8 m; a = b = R(t) (eq. 38).
    a: {initial: 2.4, final: 4.8, profile: rational, rate: 1.0}
    b: {initial: 2.4, final: 4.8, profile: rational, rate: 1.0}
    m: {initial: 1.0}             # paper: a circle (eq. 38)
    # paper: phi_i(t) by eq. (40), the same rational profile, turning the
    # triangle by 120 deg. The extracted values are garbled (0 -> 120,
    # 0 -> 120, 0 -> 0 deg cannot be a triangle); we use an equilateral
    # triangle with a vertex at the bottom, 30, 150, 270 deg, turned by
    # +120 deg to 150, 270, 390 deg.
    phase_deg:
      - {initial: 30.0, final: 150.0, profile: rational, rate: 1.0}
      - {initial: 150.0, final: 270.0, profile: rational, rate: 1.0}
      - {initial: 270.0, final: 390.0, profile: rational, rate: 1.0}
    center_x: {initial: 0.0}      # not given; the origin
    center_y: {initial: 0.0}      # not given; the origin
    # The paper's c_i = A_i^-1 is singular where a moving angle crosses an
    # axis (robots 0 and 2 cross 90 and 360 deg), which the package refuses;
    # the curve frame (unit tangent and outward normal) is orthonormal and
    # regular everywhere, and with m = 1 an angle may cross an axis.
    coupling: curve_frame
    axis_tolerance_deg: 1.0       # unused by curve_frame
  controller: &triangle_controller
    <<: *experiment_controller
    Lambda: 2.0                   # paper
    K_r: 5.0                      # paper: K_r1 = K_r2 = K_r3 = diag(5, 5)
    adaptation_gain: 0.0          # paper: known inertia in Case 1
    initial_mass_estimate: []     # unused without adaptation
  planner:
    faults: []
    abandon: []
  simulator_config: *experiment_simulator
  log_period: 0.2                 # s; one sample per control period
  random_seed: 0

paper_triangle:
  <<: *triangle
  controller:
    <<: *triangle_controller
    beta: 1.0                     # paper
    K_eps: 5.0                    # paper

paper_triangle_nonsync:
  <<: *triangle
  controller:
    <<: *triangle_controller
    beta: 0.0                     # paper: the non-synchronous baseline
    K_eps: 0.0                    # paper: the non-synchronous baseline

# Case 2 (Section V-B): parts of growing ellipses, inertia unknown.
paper_ellipse_adaptive:
  duration: 30.0                  # s; as Case 1 (the paper gives no length)
  robots:
    <<: *p3dx
    # paper: "in a straight line with the same heading angle"; the line and
    # the heading are not given. We put the robots side by side on the line
    # x = 2.6 m, 0.5 m apart, all facing +x (0 deg): robots 0 and 2 start on
    # their desired points (3 cos 30, +-sin 30) = (2.598, +-0.5) m to 2 mm,
    # robot 1 0.4 m behind its point (3, 0) m, and +x is where the formation
    # first moves (the ellipse grows along x).
    initial_position:
      - [2.6, 0.5]
      - [2.6, 0.0]
      - [2.6, -0.5]
    initial_heading_deg: 0.0
  formation:
    # paper: a(t) = a0 + (af - a0) t / (t + exp(1 - t)), eq. (41), 3 -> 5 m;
    # b(t) likewise, eq. (42), 1 -> 3 m.
    a: {initial: 3.0, final: 5.0, profile: rational, rate: 1.0}
    b: {initial: 1.0, final: 3.0, profile: rational, rate: 1.0}
    m: {initial: 1.0}             # paper: ellipses
    # paper: eq. (43), robot 0: 30 -> 75 deg, robot 1: 0 -> 25 deg, robot 2:
    # printed 30 -> 75 deg; the extraction drops minus signs, and
    # -30 -> -75 deg is the symmetric reading (EQUATIONS.md section 10).
    phase_deg:
      - {initial: 30.0, final: 75.0, profile: rational, rate: 1.0}
      - {initial: 0.0, final: 25.0, profile: rational, rate: 1.0}
      - {initial: -30.0, final: -75.0, profile: rational, rate: 1.0}
    center_x: {initial: 0.0}      # not given; the origin
    center_y: {initial: 0.0}      # not given; the origin
    # paper: "the same coupling as in case 1", A_i^-1, singular for robot 1
    # at 0 deg at t = 0; the curve frame is regular there (m = 1).
    coupling: curve_frame
    axis_tolerance_deg: 1.0       # unused by curve_frame
  controller:
    <<: *experiment_controller
    beta: 1.0                     # paper
    Lambda: 1.3                   # paper
    K_eps: 1.0                    # paper
    K_r: 10.0                     # paper: K_r1 = K_r2 = K_r3 = diag(10, 10)
    adaptation_gain: 0.1          # paper: Gamma_i = diag(0.1, 0.1), eq. (29)
    initial_mass_estimate: 0.0    # paper: "all inertias estimated to be zero"
  planner:
    faults: []
    abandon: []
  simulator_config: *experiment_simulator
  log_period: 0.2                 # s; one sample per control period
  random_seed: 0
