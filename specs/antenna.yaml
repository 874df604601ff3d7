# The seed's second study (§5, Fig. 5-7): a satellite with a two-panel flexible antenna.
# Each panel is 1840 x 640 x 100 mm, 25 kg, first natural frequency 4 Hz, modelled by 9
# massless beam elements between 10 lumped masses (emdyn.spec.flexible: Hencky bar
# chain, each element a torsion + two-bending hinge with rotational springs; the common
# Young's modulus is calibrated so the clamped panel's first bending mode is at 4 Hz).
# BE343J motors (Table II) with 100:1 gears drive the hinges bus-panel1 (motor 1) and
# panel1-panel2 (motor 2); bearing friction is neglected (static friction and viscous
# damping set to zero), gravity is zero. Motor 1's joint is locked; motor 2's driver
# gets V_in = 15 cos(pi t) V. The drivers are the robot study's current-feedback drivers
# (A = 100, R1 = 10 ohm): "the motor data used in the simulation of the robot model are
# also used", so 15 V asks for 1.5 A, 60 N*m at the hinge.
#
# Choices the seed leaves open (ours):
# - Main body (satellite bus): a 1.2 m cube of 400 kg on a free joint (6-DOF floating
#   base, quaternion), so it reacts to the motors; the spacecraft starts at rest.
# - Frames: the bus frame is at its centre; the antenna deploys along +x from the centre
#   of the bus's +x face. Panels lie in the x-y plane (640 mm along y, 100 mm thick in z),
#   their length along x.
# - Hinges turn about the panels' width axis (y): the motors fold the panels out of
#   plane, the direction in which they are most flexible (first bending mode, about y).
# - Panel 2 hangs from panel 1's tip; both start straight and deployed (q = 0).
# - Structural damping: 0.5 % of critical at the first bending frequency
#   (stiffness-proportional), a typical figure for a bolted aluminium panel.
# - The ideal-torque comparison (the seed's "user-specified torque", Fig. 6) is this spec
#   with mode: ideal (emdyn compare / --mode ideal).
format: emdyn/1
name: antenna
gravity: [0, 0, 0]

bodies:
  bus:
    mass: 400 kg
    shape: {type: box, size: [1.2, 1.2, 1.2]}
  panel1:
    flexible:
      length: 1840 mm
      width: 640 mm
      thickness: 100 mm
      mass: 25 kg
      elements: 9
      first_frequency: 4 Hz
      damping_ratio: 0.005
    markers:
      p1_tip: [1.84, 0, 0]
  panel2:
    flexible:
      length: 1840 mm
      width: 640 mm
      thickness: 100 mm
      mass: 25 kg
      elements: 9
      first_frequency: 4 Hz
      damping_ratio: 0.005
    markers:
      tip: [1.84, 0, 0]

joints:
  float:
    type: free
    parent: world
    child: bus
  hinge1:
    type: revolute
    parent: bus
    child: panel1
    axis: [0, 1, 0]
    parent_frame: {position: [0.6, 0, 0]}
    locked: true
  hinge2:
    type: revolute
    parent: panel1
    child: panel2
    axis: [0, 1, 0]
    parent_frame: {position: [1.84, 0, 0]}

motors:
  m1:
    catalog: be343j
    joint: hinge1
    gear: 100
    static_friction: 0
    damping: 0
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    input: 0 V
  m2:
    catalog: be343j
    joint: hinge2
    gear: 100
    static_friction: 0
    damping: 0
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    input: 15*cos(pi*t)
