# An optimal-input task, the motion of robot3_rest_to_rest.yaml -- rest at q = 0 to rest at
# (60, -30, 45) deg with gravity on -- in minimum time, within 340 V and 32.2 A.
# A small resistive-energy term (1e-4 s/J) makes the otherwise bang-bang optimum unique.
format: emdyn-task/1
name: robot3_min_time
spec: robot3.yaml
optimize:
  horizon: {free: true, guess: 1.0 s, min: 0.05 s, max: 3 s}
  intervals: 60
  degree: 3
  parameterization: piecewise_linear
  bounds:
    vin: 322 V
    terminal_voltage: bus
    current: peak
    amplifier: 330 V           # driver output kept 3 smoothing widths inside the bus: the
                               # current loop stays closed (see emdyn/optimization/transcription.py)
    joints: {j1: [-170 deg, 170 deg], j2: [-45 deg, 90 deg], j3: [-150 deg, 150 deg]}
  final:
    q: {j1: 60 deg, j2: -30 deg, j3: 45 deg}
    qd: rest
  objective:
    final_time: 1
    resistive_energy: 1e-4
