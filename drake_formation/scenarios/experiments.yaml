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
# Where these runs depart from the paper, and why (measured with these
# files; `drake-formation simulate --scenario NAME --set KEY=VALUE` repeats
# each measurement):
#
# - The robots roll without slipping sideways (robots.no_slip), as real
#   wheels do; the paper's model (eq. 1 with eq. 45) lets a robot slide.
# - The heading controller turns each robot along its reference velocity
#   c^-1 u (eq. 10), the velocity the synchronous law steers it to
#   (controller.heading_target: velocity), not toward its goal as eq. 23
#   does. With no-slip wheels and the goal-facing law, the synchronous
#   triangle never converges: its robots stay 6 to 7 m off their goals from
#   10 s to 60 s, stopping and starting, while the law asks for up to 180 N
#   across their headings, which the wheels cannot deliver (the synchronous
#   integral and the neighbours' terms point the force away from the goal;
#   controller.heading_target=goal duration=60; the non-synchronous run
#   converges). Turning toward the wanted force instead makes the robots
#   swing back and forth (the force depends on the robot's velocity, which
#   turns with it); the reference velocity does not depend on the heading.
# - The controller runs every 50 ms, not 200 ms. The plant here takes
#   wheel torques; at 200 ms the sampled loops with the paper's gains are
#   too slow: the heading loop, k_v h = 10 x 0.2 = 2, is on its stability
#   limit (its torque maps omega to -omega at every sample; RMS turn rate
#   4.0 rad/s over the first 10 s of paper_triangle, against 0.40 rad/s
#   at 50 ms), and paper_ellipse_adaptive blows up (the integrator fails at
#   13.6 s; controller.period=0.2 log_period=0.2). The P3-DX's own
#   controller closes its wheel loops far faster than the paper's 200-ms
#   loop, which this torque-level model does not have.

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
  no_slip: true                   # real wheels (default false: eq. 1; see above)

# The experiments' digital controller, shared by both cases.
_experiment_controller: &experiment_controller
  mode: sampled                   # paper: a digital controller
  period: 0.05                    # s; paper: 200 ms (see above)
  topology: ring                  # paper: neighbours i - 1 and i + 1 mod 3
  k_p: 10.0                       # paper: K_p = diag(10, 10)
  k_v: 10.0                       # paper: K_v = diag(10, 10)
  heading_target: velocity        # paper: goal, eq. 23 (see above)
  # Our choice: below 1 mm/s the reference velocity's direction means
  # little, and the robot keeps its heading (the package default).
  heading_velocity_deadband: 0.001  # m/s
  # Unused with heading_target velocity; the package default.
  heading_deadband: 0.001         # m

# The plant is continuous; the wheel map (47)-(48) turns the held force into
# wheel torques through the current heading, so the motion between samples
# depends on the turning heading and RK2 at the sample (the sampled-mode
# default) is not exact. Error-controlled RK3 at accuracy 1e-8 agrees with
# accuracy 1e-9 and with fixed 1-ms RK2 steps to 3 digits in every peak and
# RMS error of the three runs (e.g. paper_triangle: peak |e| 0.7641 m and
# peak |eps| 0.4809 m with all three) and is the fastest of them (about 4 s
# a run, against 6 s and 18 s).
_experiment_simulator: &experiment_simulator
  integration_scheme: runge_kutta3
  accuracy: 1.0e-8
  max_step_size: 0.01             # s
  use_error_control: true

# Case 1 (Section V-A): the triangle. Robot i sits at angle phi_i(t) on the
# triangle's circumcircle of radius R(t) (eq. 38: a = b = R, m = 1).
_triangle: &triangle
  # s; the formation has settled by then (R(20 s) = 4.8 m to 1e-7), and the
  # position errors stay inside 5 cm from 3.4 s (sync) and 3.05 s (non-sync).
  duration: 30.0
  robots:
    <<: *p3dx
    # The paper does not give the start. The robots start at rest near
    # their vertices of the initial triangle (R = 2.4 m; angles 30, 150,
    # 270 deg), facing about along the circle, the desired direction of
    # travel (counter-clockwise: phi_i + 90 deg = 120, 240, 0 deg), as if
    # placed by hand. From the exact vertices and tangents every robot would
    # do the same and eps would stay 0, an empty comparison.
    #
    # How much better synchronous control does depends on the start, so
    # the start is chosen as a typical one. Over 40 random starts (each x
    # and y within 0.15 m of the vertex, each heading within 15 deg of the
    # tangent, about robot 0 at 2.5 m on its 30-deg ray and the tangents;
    # docs/studies/triangle_random_starts.md gives the command) the
    # synchronous run had the lower peak and RMS |eps| in every start
    # (median ratios 0.62 and 0.56), with about the same position errors
    # (median ratios 0.93 peak, 0.96 RMS); every run of both ended within
    # 0.2 mm of its goal. This start is that study's sample 13, the one
    # nearest those medians, rounded to 1 mm and 0.1 deg.
    initial_position:
      - [2.299, 1.395]
      - [-1.994, 1.268]
      - [0.022, -2.362]
    initial_heading_deg: [118.9, 248.6, 12.0]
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
  log_period: 0.05                # s; one sample per control period
  random_seed: 0

paper_triangle:
  <<: *triangle
  description: "Section V-A, Figs. 9-13: 3 differential-drive robots keep a turning triangle, synchronous"
  controller:
    <<: *triangle_controller
    beta: 1.0                     # paper
    K_eps: 5.0                    # paper

paper_triangle_nonsync:
  <<: *triangle
  description: "Section V-A, Fig. 11: paper_triangle without synchronization"
  controller:
    <<: *triangle_controller
    beta: 0.0                     # paper: the non-synchronous baseline
    K_eps: 0.0                    # paper: the non-synchronous baseline

# Case 2 (Section V-B): parts of growing ellipses, inertia unknown.
paper_ellipse_adaptive:
  description: "Section V-B, Figs. 14-16: growing ellipses with masses estimated from zero (eqs. 28-29)"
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
    # -30 -> -75 deg is the symmetric reading (docs/equations.md section 10).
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
  log_period: 0.05                # s; one sample per control period
  random_seed: 0
