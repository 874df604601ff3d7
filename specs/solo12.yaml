# Solo12, the open quadruped of the Open Dynamic Robot Initiative, from its URDF
# (specs/urdf/solo12.urdf) on a floating base: twelve joints driven by the catalogue's
# BE343J through 9:1 (not Solo's own actuators: an overlay to size against), falling
# freely under gravity while its legs move.
format: emdyn/1
name: solo12
description: Solo12 from its URDF on a free base, BE343J motors through 9:1 on its twelve joints
gravity: [0, 0, -9.81]
mechanism:
  urdf: urdf/solo12.urdf
  floating: true
motors:
  m_FL_HAA: {catalog: be343j, joint: FL_HAA, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 0.0}}
  m_FL_HFE: {catalog: be343j, joint: FL_HFE, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 0.7}}
  m_FL_KFE: {catalog: be343j, joint: FL_KFE, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 1.4}}
  m_FR_HAA: {catalog: be343j, joint: FR_HAA, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 2.1}}
  m_FR_HFE: {catalog: be343j, joint: FR_HFE, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 2.8}}
  m_FR_KFE: {catalog: be343j, joint: FR_KFE, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 3.5}}
  m_HL_HAA: {catalog: be343j, joint: HL_HAA, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 4.2}}
  m_HL_HFE: {catalog: be343j, joint: HL_HFE, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 4.9}}
  m_HL_KFE: {catalog: be343j, joint: HL_KFE, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 5.6}}
  m_HR_HAA: {catalog: be343j, joint: HR_HAA, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 6.3}}
  m_HR_HFE: {catalog: be343j, joint: HR_HFE, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 7.0}}
  m_HR_KFE: {catalog: be343j, joint: HR_KFE, gear: 9, driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}, input: {type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: 7.7}}
