# The Franka Panda arm from its URDF (specs/urdf/panda.urdf): seven joints driven by the
# catalogue's BE343J through 100:1 (not Franka's own drives: an overlay to size against),
# the left finger by one through 200 rad/m; the right finger mimics the left (one
# coordinate). The URDF's finger damping becomes a joint_friction element.
format: emdyn/1
name: panda
description: Franka Panda from its URDF, BE343J motors on the seven joints and the gripper
gravity: [0, 0, -9.81]
mechanism:
  urdf: urdf/panda.urdf
motors:
  m_panda_joint1: {catalog: be343j, joint: panda_joint1, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 0.0}}
  m_panda_joint2: {catalog: be343j, joint: panda_joint2, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 0.7}}
  m_panda_joint3: {catalog: be343j, joint: panda_joint3, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 1.4}}
  m_panda_joint4: {catalog: be343j, joint: panda_joint4, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 2.1}}
  m_panda_joint5: {catalog: be343j, joint: panda_joint5, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 2.8}}
  m_panda_joint6: {catalog: be343j, joint: panda_joint6, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 3.5}}
  m_panda_joint7: {catalog: be343j, joint: panda_joint7, gear: 100, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 4.2}}
  m_finger: {catalog: be343j, joint: panda_finger_joint1, gear: 200, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 1 Hz}}
