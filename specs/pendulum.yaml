# A uniform 0.5 m, 1 kg rod pendulum hanging from a BE343J through a 50:1 gear, driven
# by a 0.5 Hz, 20 V sine on the terminals (voltage driver). It hangs along -Y at q = 0.
format: emdyn/1
name: pendulum
gravity: [0, -9.81, 0]

bodies:
  rod:
    mass: 1 kg
    shape: {type: rod, length: 0.5 m, axis: y, center: [0, -0.25, 0]}
    markers:
      bob: [0, -0.5, 0]

joints:
  pivot:
    type: revolute
    parent: world
    child: rod
    axis: [0, 0, 1]
    q0: 10 deg

motors:
  m1:
    catalog: be343j
    joint: pivot
    gear: 50
    driver: voltage
    input: {type: sine, amplitude: 20 V, frequency: 0.5 Hz}
