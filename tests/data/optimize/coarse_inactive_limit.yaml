# motor_inertia through 3 rad in 0.3 s on 14 piecewise-constant intervals: the optimizer's
# current peaks at 1.9 A, far below its 5 A limit, but the C re-simulation of the held
# inputs reaches 5.26 A between the collocation points (a grid too coarse for the motion,
# not a limit to back off; tests/test_optimize.py).
format: emdyn-task/1
spec: motor_inertia.yaml              # specs/motor_inertia.yaml, copied beside it by the test
optimize:
  horizon: 0.3 s
  intervals: 14
  degree: 3
  parameterization: piecewise_constant
  bounds:
    current: 5 A
  final:
    q: {shaft: 3 rad}
    qd: rest
  objective:
    resistive_energy: 1
