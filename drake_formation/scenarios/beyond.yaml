# Beyond the paper: what the package adds to the law of Sun, Wang, Shang and
# Feng (IEEE T-RO 2009), one scenario per feature (docs/equations.md,
# section 11). Units: m, kg, s, deg. Robot indices are zero-based.
#
# Root keys beginning with an underscore are private (YAML anchors).

_crossing: &crossing
  duration: 12.0                  # s; the formation has settled by then
  robots:
    count: 4
    # Unequal masses: two equal robots meeting head-on would meet the
    # filter's symmetric braking exactly (a standstill is then possible).
    mass: [1.0, 1.2, 1.4, 1.6]    # kg
  formation:
    a: {initial: 1.5}             # m
    b: {initial: 1.0}             # m
    m: {initial: 1.0}             # an ellipse throughout
    # The phases cross the axes, where the inverse-shape coupling is
    # singular; the curve frame is not.
    coupling: curve_frame
    # Two halves swap sides: robots 0 and 1 turn by +180 deg, robots 2 and 3
    # by -180 deg, so that robots meet on the left and the right of the
    # ellipse (1/e of the turn left after 2 s).
    phase_deg:
      - {initial: 40.0, final: 220.0, profile: exponential, rate: 0.5}
      - {initial: 140.0, final: 320.0, profile: exponential, rate: 0.5}
      - {initial: 225.0, final: 45.0, profile: exponential, rate: 0.5}
      - {initial: 325.0, final: 145.0, profile: exponential, rate: 0.5}

crossing:
  <<: *crossing
  description: "Two halves of four robots swap sides of an ellipse: they pass within 1.5 mm of each other"

crossing_safe:
  <<: *crossing
  description: "The crossing with the safety filter (0.3 m) and conditional anti-windup: no pair closer than 0.3 m"
  safety:
    min_distance: 0.3             # m
    gain: 20.0                    # 1/s (at 5 the barrier brakes from afar,
                                  # and the law pushes back with 8.5 kN)
  controller:
    # The filter holds robots back as saturation does; without anti-windup
    # the synchronous law's integral winds up against it and runs away
    # (docs/equations.md, section 11.12).
    anti_windup: conditional
