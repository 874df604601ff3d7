# robot3 with a parallelogram drive of joint 3, the layout of many palletizing arms:
# motor m3 sits on the base link (link1) at joint 2's axis and turns a 0.1 m lever; a
# 0.42 m rod, parallel to link2, connects the lever's end to a point 0.1 m below joint 3
# on link3. Lever, link2, rod and link3's lever arm form a parallelogram, so link3 keeps
# the lever's absolute angle: the motor on j3drive sets link3's orientation in the
# vertical plane, and joint 3 itself is passive. The cut joint `close` closes the loop.
# Everything else (bodies, motors, inputs, frame choices) is specs/robot3.yaml's.
format: emdyn/1
name: robot3_parallelogram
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
  lever:
    mass: 0.5 kg
    shape: {type: rod, length: 0.1 m, axis: y, center: [0, -0.05, 0]}
  rod:
    mass: 1 kg
    shape: {type: rod, length: 0.42 m, axis: x, center: [0.21, 0, 0]}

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

  j3drive:
    type: revolute
    parent: link1
    child: lever
    axis: [0, 0, 1]
    parent_frame: {position: [0, 0.4, 0]}
  jrod:
    type: revolute
    parent: lever
    child: rod
    axis: [0, 0, 1]
    parent_frame: {position: [0, -0.1, 0]}
  close:
    type: revolute
    cut: true
    parent: link3
    child: rod
    axis: [0, 0, 1]
    parent_frame: {position: [0, -0.1, 0]}
    child_frame: {position: [0.42, 0, 0]}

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
    joint: j3drive
    gear: 199
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    command: torque
    input: {type: step, times: [0, 1, 2], levels: [100 N*mm, -100 N*mm, 0]}
