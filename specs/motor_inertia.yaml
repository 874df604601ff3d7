# One BE343J through a 10:1 gear on a 0.01 kg*m^2 inertia, 24 V step on the terminals.
# Coulomb friction is switched off so the system is linear and has a closed-form solution
# (the tests use it): J w' = N Kb I - N^2 b w,  La I' = V - Ra I - Ka N w,
# with J = 0.01 + N^2 * 7.1e-5 kg*m^2.
format: emdyn/1
name: motor_inertia
gravity: [0, 0, 0]

bodies:
  flywheel:
    mass: 1 kg
    inertia: {xx: 0.01, yy: 0.01, zz: 0.01}

joints:
  shaft:
    type: revolute
    parent: world
    child: flywheel
    axis: [0, 0, 1]

motors:
  m1:
    catalog: be343j
    joint: shaft
    gear: 10
    static_friction: 0
    driver: voltage
    input: {type: step, times: [0], levels: [24 V]}
