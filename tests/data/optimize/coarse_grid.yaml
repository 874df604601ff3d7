# Deliberately too coarse: 3 intervals of degree-1 Radau (implicit Euler) for 2 s of the
# linear motor, so the C re-simulation of the optimized inputs strays from the optimizer's
# motion and overshoots the active current limit between collocation points
# (tests/test_optimize.py: `emdyn optimize` exits 3).
format: emdyn-task/1
spec: linear_motor.yaml
optimize:
  horizon: 2 s
  intervals: 8
  degree: 1
  bounds:
    current: 3.0 A
  final:
    q: {shaft: 1 rad}
    qd: rest
  objective:
    input_effort: 1
