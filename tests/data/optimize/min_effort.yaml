# Minimum input effort (integral of V^2 dt) rest-to-rest of the linear motor: closed form
# from the controllability Gramian (tests/test_optimize.py).
format: emdyn-task/1
spec: linear_motor.yaml
optimize:
  horizon: 2 s
  intervals: 40
  degree: 3
  final:
    q: {shaft: 1 rad}
    qd: rest
  objective:
    input_effort: 1
