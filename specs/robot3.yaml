# The seed paper's 3-axis industrial robot (Fig. 1, Table I), each joint driven by a
# Parker BE343J (Table II) through a 199:1 gear and a current-feedback driver
# (Fig. 2, A = 100, R1 = 10 ohm).
#
# Table I gives only sizes, masses and rotation axes. Frame choices (ours, as the paper
# gives none):
# - Y is up; gravity is -9.81 m/s^2 along Y.
# - All body frames are parallel to the world at q = 0; the arm then lies horizontal
#   along +X, at rest, with zero motor currents.
# - Joint 1 at the world origin turns about -Y; body 1 is a uniform cylinder from y = 0
#   to y = 0.4 m (diameter 0.32 m).
# - Joint 2 at the top centre of the cylinder turns about +Z; body 2 is a uniform box
#   0.42 (x, along the link) x 0.18 (y) x 0.16 (z) m spanning x in [0, 0.42] from joint 2.
# - Joint 3 at body 2's far end turns about +Z; body 3 is a uniform box 0.40 x 0.12 x 0.12 m
#   spanning x in [0, 0.40]; the marker `tip` is at its far end.
#
# Inputs: reference joint torques 500, 500 and 100 N*mm as a step pattern (+T on
# 0-1 s, -T on 1-2 s, 0 after). `command: torque` turns them into the driver input
# voltage by Eq. 24 (V_in = T R1 / (N Kb)): 62.50, 62.50 and 12.50 mV.
format: emdyn/1
name: robot3
gravity: [0, -9.81, 0]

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
    joint: j1
    gear: 199
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    command: torque
    input: {type: step, times: [0, 1, 2], levels: [500 N*mm, -500 N*mm, 0]}
  m2:
    catalog: be343j
    joint: j2
    gear: 199
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    command: torque
    input: {type: step, times: [0, 1, 2], levels: [500 N*mm, -500 N*mm, 0]}
  m3:
    catalog: be343j
    joint: j3
    gear: 199
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    command: torque
    input: {type: step, times: [0, 1, 2], levels: [100 N*mm, -100 N*mm, 0]}
