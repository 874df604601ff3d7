# A linear motor + inertia for the closed-form optimal-input test (tests/test_optimize.py).
# specs/motor_inertia.yaml with the armature inductance and Coulomb friction removed and a
# 1 kg*m^2 flywheel on a 1:1 gear, so the system is linear with one slow time constant
# (J Ra / (Ka Kb) ~ 5 s): with I = (V - Ka w) / Ra,
#   q' = w,   J w' = (Kb / Ra) V - (Ka Kb / Ra + b) w,   J = 1 + 7.1e-5 kg*m^2.
format: emdyn/1
name: linear_motor
gravity: [0, 0, 0]

bodies:
  flywheel:
    mass: 1 kg
    inertia: {xx: 1, yy: 1, zz: 1}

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
    gear: 1
    La: 0
    static_friction: 0
    driver: voltage
    input: 0 V
