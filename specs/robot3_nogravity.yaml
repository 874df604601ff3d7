# The seed's 3-axis robot (robot3.yaml) in the reading that makes its Fig. 3 and 4
# plausible: no gravity and no motor Coulomb friction. Everything else (bodies, joints,
# BE343J motors, 199:1 gears, current-feedback drivers A = 100, R1 = 10 ohm, step
# inputs 500/500/100 N*mm) is robot3.yaml's. See docs/seed_studies.md.
#
# Why this reading (numbers at the joint, gear N = 199):
# - Gravity: holding the horizontal arm needs about 73 N*m at joint 2, against 0.5 N*m
#   commanded. With gravity the arm falls and drives the motors as generators: the
#   generated torque of joints 2 and 3 rises far above the reference instead of
#   starting near it and decaying (seed Fig. 3). No direction of gravity unloads all
#   three joints (joint 1 is perpendicular to joints 2 and 3), so the paper's curves
#   most likely come from a gravity-free setting.
# - Coulomb friction: BE343J's 0.029 N*m at the motor is N * 0.029 = 5.8 N*m at the
#   joint, above the 0.5 N*m command, so the motor-driven joints would not break away
#   and the generated torque would stay flat. Fig. 3's decay needs the joints to move
#   (back-EMF Ka N q'); the seed neglects bearing friction for its antenna study too.
#   Viscous damping (1.2e-2 N*m/krpm) is kept.
format: emdyn/1
name: robot3_nogravity
gravity: [0, 0, 0]

bodies:
  link1:
    mass: 20 kg
    shape: {type: cylinder, radius: 160 mm, length: 400 mm, axis: y, center: [0, 0.2, 0]}
  link2:
    mass: 12 kg
    shape: {type: box, size: [0.42, 0.18, 0.16], center: [0.21, 0, 0]}
  link3:
    mass: 8 kg
    shape: {type: box, size: [0.40, 0.12, 0.12], center: [0.20, 0, 0]}
    markers:
      tip: [0.40, 0, 0]

joints:
  j1:
    type: revolute
    parent: world
    child: link1
    axis: [0, -1, 0]
  j2:
    type: revolute
    parent: link1
    child: link2
    axis: [0, 0, 1]
    parent_frame: {position: [0, 0.4, 0]}
  j3:
    type: revolute
    parent: link2
    child: link3
    axis: [0, 0, 1]
    parent_frame: {position: [0.42, 0, 0]}

motors:
  m1:
    catalog: be343j
    static_friction: 0 N*m
    joint: j1
    gear: 199
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    command: torque
    input: {type: step, times: [0, 1, 2], levels: [500 N*mm, -500 N*mm, 0]}
  m2:
    catalog: be343j
    static_friction: 0 N*m
    joint: j2
    gear: 199
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    command: torque
    input: {type: step, times: [0, 1, 2], levels: [500 N*mm, -500 N*mm, 0]}
  m3:
    catalog: be343j
    static_friction: 0 N*m
    joint: j3
    gear: 199
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    command: torque
    input: {type: step, times: [0, 1, 2], levels: [100 N*mm, -100 N*mm, 0]}
