# An optimal-input task: slew the antenna's panel 2 by 30 deg in 3 s and leave it with minimal
# residual vibration. Solved on specs/antenna_slew.yaml, the exact in-plane reduction of
# specs/antenna.yaml (22 of 61 DOF, 46 of 125 states; see its header); tests and
# benchmarks/bench_optimize.py re-simulate the input on the full antenna.
#   emdyn optimize specs/antenna_slew_task.yaml
# Baseline: the spec's own input (also the warm start), the plain cosine
# V_in = 1.187 cos(pi t / 3 s) V, then 0 V, which also ends at 30 deg.
#
# - The objective is the vibration energy left in the 18 bending springs at T, plus the
#   resistive energy as a regularizer: many inputs leave no vibration, the cheapest is
#   well defined. Weights: the cosine leaves ~3e-3 J of vibration, the slew ~0.02 J of
#   resistive loss.
# - V_in(T) = 0: the input returns to zero with no jump after T (a jump is a torque step
#   that would ring the panels again).
# - 100 intervals (h = 30 ms, ~9 per period of the first mode, 3.68 Hz): with 60 the
#   grid under-resolves the 14-37 Hz modes and the re-simulated vibration at T is 70x
#   larger.
# - tol 1e-4: IPOPT is at the vibration optimum after ~6 iterations; the rest is a slow
#   creep in resistive energy (60 intervals: 0.0186 -> 0.0165 J in 286 more iterations,
#   800 s) that changes nothing the task is about.
# - expand: false. SX-expanding the whole NLP's Hessian for this 22-DOF chain took more
#   than 7 min and 2.7 GB (unfinished) at 60 intervals; unexpanded it builds in ~20 s.
format: emdyn-task/1
name: antenna_slew
spec: antenna_slew.yaml
optimize:
  horizon: 3 s
  intervals: 100
  degree: 3
  free_inputs: [m2]
  parameterization: piecewise_linear
  bounds:
    vin: 322 V                 # defaults spelled out: R1 * I_peak, bus, peak current
    terminal_voltage: bus
    current: peak
  final:
    q: {hinge2: 30 deg}
    qd: {hinge2: 0}
    vin: {m2: 0 V}
  objective:
    residual_vibration:
      weight: 1000
      elements: [panel1_e1_by_k, panel1_e2_by_k, panel1_e3_by_k, panel1_e4_by_k, panel1_e5_by_k,
                 panel1_e6_by_k, panel1_e7_by_k, panel1_e8_by_k, panel1_e9_by_k,
                 panel2_e1_by_k, panel2_e2_by_k, panel2_e3_by_k, panel2_e4_by_k, panel2_e5_by_k,
                 panel2_e6_by_k, panel2_e7_by_k, panel2_e8_by_k, panel2_e9_by_k]
    resistive_energy: 1
  solver: {tol: 1e-4, expand: false}
