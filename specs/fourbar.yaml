# A planar crank-rocker four-bar driven by a BE343J on the crank through a 20:1 gear and
# a 12 V step on the motor terminals (voltage driver).
# Ground 0.4 m (pivots at x = 0 and x = 0.4), crank 0.1 m, coupler 0.35 m, rocker 0.3 m;
# links are uniform rods of 1 kg/m; gravity -9.81 m/s^2 along y; every axis +z.
# Tree: world -j1- crank -j2- coupler -j3- rocker; the cut joint j4 closes the loop
# between the rocker's free end and the ground pivot at x = 0.4 m.
# Start: at rest, crank at 90 deg, the coupler-rocker joint above the ground line. The
# angles of j2 and j3 below are approximate: assembly solves them from the loop
# (j2 = -58.60 deg, j3 = -101.67 deg), holding the motor-driven j1 at 90 deg.
format: emdyn/1
name: fourbar
gravity: [0, -9.81, 0]

bodies:
  crank:
    mass: 0.1 kg
    shape: {type: rod, length: 0.1 m, axis: x, center: [0.05, 0, 0]}
  coupler:
    mass: 0.35 kg
    shape: {type: rod, length: 0.35 m, axis: x, center: [0.175, 0, 0]}
    markers:
      # the coupler point: 0.1 m off the coupler's midpoint, it traces the mechanism's
      # coupler curve (and is the end effector `emdyn compare` follows)
      tip: [0.175, 0.1, 0]
  rocker:
    mass: 0.3 kg
    shape: {type: rod, length: 0.3 m, axis: x, center: [0.15, 0, 0]}

joints:
  j1:
    type: revolute
    parent: world
    child: crank
    axis: [0, 0, 1]
    q0: 90 deg
  j2:
    type: revolute
    parent: crank
    child: coupler
    axis: [0, 0, 1]
    parent_frame: {position: [0.1, 0, 0]}
    q0: -60 deg
  j3:
    type: revolute
    parent: coupler
    child: rocker
    axis: [0, 0, 1]
    parent_frame: {position: [0.35, 0, 0]}
    q0: -100 deg
  j4:
    type: revolute
    cut: true
    parent: world
    child: rocker
    axis: [0, 0, 1]
    parent_frame: {position: [0.4, 0, 0]}
    child_frame: {position: [0.3, 0, 0]}

motors:
  m1:
    catalog: be343j
    joint: j1
    gear: 20
    driver: voltage
    input: {type: step, times: [0], levels: [12 V]}
