# Deliberately infeasible: 1 rad in 0.1 s, with at most 1 A (0.4 N*m on 1 kg*m^2 moves
# the flywheel by ~2 mrad in 0.1 s).
format: emdyn-task/1
spec: linear_motor.yaml
optimize:
  horizon: 0.1 s
  intervals: 20
  bounds:
    current: 1 A
  final:
    q: {shaft: 1 rad}
    qd: rest
  objective:
    input_effort: 1
