# Deliberately too coarse: 8 intervals of degree-1 Radau (implicit Euler) for 2 s of the
# linear motor, so the C re-simulation of the optimized inputs strays from the optimizer's
# motion (exit 3), and overshoots the active 3 A limit between collocation points by 2.4 %
# until the limit is backed off (tests/test_optimize.py).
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
