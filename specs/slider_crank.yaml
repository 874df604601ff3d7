# A motor-driven slider-crank: crank 0.1 m, connecting rod 0.3 m (uniform rods of 2 and
# 1 kg/m), a 0.5 kg slider on a prismatic joint along x with a viscous guide (2 N*s/m).
# A BE343J turns the crank through a 20:1 gear, 12 V step on its terminals.
# Tree: world -j1- crank -j2- rod, and world -slide- slider; the cut joint pin closes
# the loop between the rod's far end and the slider. Gravity -9.81 m/s^2 along y.
# Start at rest with the crank at 90 deg: the rod end on the x axis at
# x = sqrt(0.3^2 - 0.1^2) = 0.28284 m (j2 = -109.47 deg); q0 below are approximate and
# assembly solves them, holding the motor-driven crank.
format: emdyn/1
name: slider_crank
gravity: [0, -9.81, 0]

bodies:
  crank:
    mass: 0.2 kg
    shape: {type: rod, length: 0.1 m, axis: x, center: [0.05, 0, 0]}
  rod:
    mass: 0.3 kg
    shape: {type: rod, length: 0.3 m, axis: x, center: [0.15, 0, 0]}
  slider:
    mass: 0.5 kg
    shape: {type: box, size: [0.06, 0.04, 0.04]}
    markers:
      piston: [0, 0, 0]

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
    child: rod
    axis: [0, 0, 1]
    parent_frame: {position: [0.1, 0, 0]}
    q0: -110 deg
  slide:
    type: prismatic
    parent: world
    child: slider
    axis: [1, 0, 0]
    q0: 0.28 m
  pin:
    type: revolute
    cut: true
    parent: slider
    child: rod
    axis: [0, 0, 1]
    child_frame: {position: [0.3, 0, 0]}

force_elements:
  guide:
    type: spring_damper
    joint: slide
    damping: 2 N*s/m

motors:
  m1:
    catalog: be343j
    joint: j1
    gear: 20
    driver: voltage
    input: {type: step, times: [0], levels: [12 V]}
