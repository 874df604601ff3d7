# The UR5 arm from its URDF (specs/urdf/ur5_robot.urdf), every joint driven by a Maxon
# BE343J through 100:1 and a current-feedback driver, with small sine voltages.
format: emdyn/1
name: ur5
description: UR5 from its URDF, six BE343J motors through 100:1 gears
gravity: [0, 0, -9.81]
mechanism:
  urdf: urdf/ur5_robot.urdf
bodies:
  tool0:
    markers:
      flange: [0, 0, 0]
motors:
  m1: {catalog: be343j, joint: shoulder_pan_joint, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz}}
  m2: {catalog: be343j, joint: shoulder_lift_joint, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 0.7}}
  m3: {catalog: be343j, joint: elbow_joint, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 1.4}}
  m4: {catalog: be343j, joint: wrist_1_joint, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 2.1}}
  m5: {catalog: be343j, joint: wrist_2_joint, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 2.8}}
  m6: {catalog: be343j, joint: wrist_3_joint, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 3.5}}
