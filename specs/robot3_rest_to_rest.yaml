# An optimal-input task: robot3 (specs/robot3.yaml) from rest at q = 0 to rest at (60, -30, 45) deg
# in 1.5 s with gravity on, at minimum resistive energy, within the motors' and drivers'
# limits. Solve and verify with:  emdyn optimize specs/robot3_rest_to_rest.yaml
format: emdyn-task/1
name: robot3_rest_to_rest
spec: robot3.yaml
optimize:
  horizon: 1.5 s
  intervals: 60
  degree: 3
  free_inputs: [m1, m2, m3]
  parameterization: piecewise_linear
  bounds:
    vin: 322 V                 # = R1 * I_peak: the input that commands the peak current (Eq. 24)
    terminal_voltage: bus      # |m.v| <= 340 V
    current: peak              # |m.i| <= 32.2 A
    amplifier: 330 V           # driver output kept 3 smoothing widths inside the bus: the
                               # current loop stays closed (see emdyn/optimization/transcription.py)
    joints: {j1: [-170 deg, 170 deg], j2: [-45 deg, 90 deg], j3: [-150 deg, 150 deg]}
  final:
    q: {j1: 60 deg, j2: -30 deg, j3: 45 deg}
    qd: rest
  objective:
    resistive_energy: 1        # integral of sum Ra I^2 dt [J]
