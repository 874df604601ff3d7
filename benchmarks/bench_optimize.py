"""Benchmark of optimal input design: emdyn's Radau collocation vs CasADi-integrator multiple shooting.

For the shipped tasks (a) specs/robot3_rest_to_rest.yaml and (b) specs/robot3_min_time.yaml
(and, emdyn only, (c) specs/antenna_slew_task.yaml: its input re-simulated on the full antenna
against the plain cosine input, residual vibration energy by emdyn.optimize.vibration):

- **emdyn**: ``emdyn.optimize`` (Radau IIA collocation on the model residual, exact Hessian,
  friction continuation, grid refinement), then ``plan.verify()`` (C BDF re-simulation).
- **multiple shooting**: the same model, bounds, boundary conditions and objective, with
  CasADi's own ``integrator`` (CVODES BDF on the explicit form ``x' = -(dF/dx')^-1 F(t, x, 0, p, u)``;
  the residual is affine in x', and IDAS' consistent-initialization failed in its sensitivities)
  on each of ``--shooting-intervals`` intervals, piecewise-linear inputs, limits imposed at the
  shooting nodes, limited-memory Hessian (exact second-order IDAS sensitivities are not
  practical here), the same warm start (simulation of the spec's inputs) and IPOPT. Its
  inputs are re-simulated with the same C verification.

Writes the table between ``<!-- bench_optimize:start -->`` and ``<!-- bench_optimize:end -->``
in benchmarks/README.md (creating the markers at the end if absent)::

    python benchmarks/bench_optimize.py [--shooting-intervals 30] [--shooting-max-iter 300]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import casadi as ca
import numpy as np

import emdyn
from emdyn.electrical import signals as sig
from emdyn.optimization import load_task, optimize
from emdyn.optimization.verify import VERIFY_ATOL, VERIFY_RTOL
from emdyn.optimization.vibration import residual_vibration

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "benchmarks" / "README.md"
START, END = "<!-- bench_optimize:start -->", "<!-- bench_optimize:end -->"
TASKS = ("robot3_rest_to_rest", "robot3_min_time")
#: (c): solved on the in-plane antenna, judged on the full one over SETTLE s after T.
ANTENNA_TASK, ANTENNA_FULL = "antenna_slew_task", "antenna"
SETTLE = 2.0
#: Wall-time budget [s] of each multiple-shooting solve (it needs ~3 s per iteration here).
WALL_LIMIT = 240.0


def multiple_shooting(task, n_intervals: int, max_iter: int):
    """Solve ``task`` by multiple shooting with CasADi's IDAS integrator; returns a row dict."""
    model = task.model
    p = model.parameter_vector()
    nx, nu = len(model.states), len(model.spec.motors)
    free = [i for i, m in enumerate(model.spec.motors) if m.name in task.free_inputs]
    nf = len(free)
    names = model.output_names
    t_build = time.perf_counter()
    # one shooting interval on unit time s in [0, 1]: t = t0 + s * h
    x = ca.SX.sym("x", nx)
    xd = ca.SX.sym("xd", nx)
    s = ca.SX.sym("s")
    ua, ub = ca.SX.sym("ua", nf), ca.SX.sym("ub", nf)
    t0, h = ca.SX.sym("t0"), ca.SX.sym("h")
    t = t0 + s * h
    u = [None] * nu
    for k, i in enumerate(free):
        u[i] = (1 - s) * ua[k] + s * ub[k]
    for i in range(nu):
        if u[i] is None:
            u[i] = model.inputs[i].signal.casadi(t)
    u = ca.vertcat(*u)
    # the residual is affine in x': x' = -(dF/dx')^-1 F(t, x, 0) -- an explicit stiff ODE
    Fres = model.residual(t, x, xd, ca.DM(p), u)
    z = -ca.solve(ca.jacobian(Fres, xd), ca.substitute(Fres, xd, ca.DM.zeros(nx)))
    y = ca.substitute(model.outputs(t, x, xd, ca.DM(p), u), xd, z)
    L = 0
    for term in task.objective:
        if term.kind == "resistive_energy":
            L += term.weight * sum(y[names.index(f"{m.name}.loss_resistive")] for m in model.spec.motors)
        elif term.kind == "input_effort":
            L += term.weight * sum(u[i] ** 2 for i in free)
    dae = {"x": x, "t": s, "p": ca.vertcat(ua, ub, t0, h), "ode": h * z, "quad": h * L}
    F = ca.integrator("F", "cvodes", dae, 0.0, 1.0, {"abstol": 1e-10, "reltol": 1e-8, "max_num_steps": 20000})
    # NLP
    N = n_intervals
    X = ca.MX.sym("X", nx, N + 1)
    U = ca.MX.sym("U", nf, N + 1)
    T = ca.MX.sym("T") if task.horizon.free else task.horizon.T
    Tfree = task.horizon.free
    hh = T / N
    g, J = [], 0
    Fm = F.map(N, "thread", 2)
    t0s = ca.horzcat(*[k * hh for k in range(N)])
    res = Fm(x0=X[:, :N], p=ca.vertcat(U[:, :N], U[:, 1:], t0s, ca.repmat(hh, 1, N)))
    g.append(ca.vec(res["xf"] - X[:, 1:]))
    J = ca.sum2(res["qf"])
    for term in task.objective:
        if term.kind == "final_time":
            J += term.weight * T
    # terminal voltage / amplifier limits at the shooting nodes
    lim_rows = []
    for m in model.spec.motors:
        for kind, table in (("v", task.bounds.terminal_voltage), ("amplifier", task.bounds.amplifier)):
            if table.get(m.name) is not None:
                lim_rows.append((names.index(f"{m.name}.{kind}"), table[m.name]))
    w = ca.vertcat(ca.vec(X), ca.vec(U), *( [T] if Tfree else []))
    G = ca.vertcat(*g)
    # outputs at each interval's end node
    yfun = ca.Function("y", [x, s, ua, ub, t0, h], [y])
    yk = [yfun(X[:, k + 1], 1.0, U[:, k], U[:, k + 1], k * hh, hh) for k in range(N)]
    path = ca.vertcat(*[ca.vertcat(*[yy[r] for r, _ in lim_rows]) for yy in yk])
    nlp = {"x": w, "f": J, "g": ca.vertcat(G, path)}
    solver = ca.nlpsol("ms", "ipopt", nlp, {"ipopt.hessian_approximation": "limited-memory",
                                            "ipopt.max_iter": max_iter, "ipopt.tol": 1e-6,
                                            "ipopt.max_wall_time": WALL_LIMIT,
                                            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    build_s = time.perf_counter() - t_build
    # bounds
    x0 = model.default_x0()
    lbX = np.full((nx, N + 1), -np.inf)
    ubX = np.full((nx, N + 1), np.inf)
    lbX[:, 0] = ubX[:, 0] = x0
    st = model.state_names
    for m in model.spec.motors:
        lim = task.bounds.current.get(m.name)
        if lim is not None:
            lbX[st.index(f"{m.name}.i"), 1:], ubX[st.index(f"{m.name}.i"), 1:] = -lim, lim
    for j, (lo, hi) in task.bounds.joints.items():
        lbX[st.index(f"{j}.q"), 1:], ubX[st.index(f"{j}.q"), 1:] = lo, hi
    for j, v in task.final_q.items():
        lbX[st.index(f"{j}.q"), -1] = ubX[st.index(f"{j}.q"), -1] = v
    for j, v in task.final_qd.items():
        lbX[st.index(f"{j}.qd"), -1] = ubX[st.index(f"{j}.qd"), -1] = v
    vin = np.array([task.bounds.vin[model.spec.motors[i].name] for i in free])
    lbU, ubU = np.tile(-vin[:, None], N + 1), np.tile(vin[:, None], N + 1)
    lbx = np.concatenate([lbX.ravel(order="F"), lbU.ravel(order="F")] + ([[task.horizon.lower]] if Tfree else []))
    ubx = np.concatenate([ubX.ravel(order="F"), ubU.ravel(order="F")] + ([[task.horizon.upper]] if Tfree else []))
    lims = np.array([lim for _, lim in lim_rows] * N)
    lbg = np.concatenate([np.zeros(G.numel()), -lims])
    ubg = np.concatenate([np.zeros(G.numel()), lims])
    # warm start: simulation of the spec's inputs
    T0 = task.horizon.T
    times = np.linspace(0.0, T0, N + 1)
    sim = emdyn.compile(model)
    Xs = sim.simulate(T0, t_eval=times, rtol=1e-6).x.T
    Us = np.array([[model.inputs[i].signal.value(tt) for tt in times] for i in free])
    w0 = np.concatenate([Xs.ravel(order="F"), Us.ravel(order="F")] + ([[T0]] if Tfree else []))
    t_solve = time.perf_counter()
    sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    solve_s = time.perf_counter() - t_solve
    stats = solver.stats()
    wopt = np.array(sol["x"]).ravel()
    Topt = float(wopt[-1]) if Tfree else T0
    Uopt = wopt[nx * (N + 1):nx * (N + 1) + nf * (N + 1)].reshape(nf, N + 1, order="F")
    Xopt = wopt[:nx * (N + 1)].reshape(nx, N + 1, order="F")
    tn = np.linspace(0.0, Topt, N + 1)
    inputs = {model.spec.motors[i].name: sig.TableSignal(tuple(tn), tuple(Uopt[k]), "linear")
              for k, i in enumerate(free)}
    try:
        res_sim = sim.simulate(Topt, t_eval=tn, rtol=VERIFY_RTOL, atol=VERIFY_ATOL, inputs=inputs)
        nq = model.tree.nq
        err = float(np.max(np.abs(res_sim.x[:, :nq] - Xopt[:nq].T)))
    except Exception as exc:  # noqa: BLE001 -- a failed re-simulation is a table entry, not a crash
        err = float("nan")
        print(f"  re-simulation failed: {exc}")
    return {"method": f"CasADi CVODES multiple shooting ({N} intervals, L-BFGS)", "status": stats["return_status"],
            "iterations": stats["iter_count"], "objective": float(sol["f"]), "T": Topt, "build": build_s,
            "solve": solve_s, "error": err}


def emdyn_row(task):
    t0 = time.perf_counter()
    plan = optimize(task)
    total = time.perf_counter() - t0
    ver = plan.verify()
    r = plan.report
    return {"method": f"emdyn Radau IIA d={task.degree} ({task.intervals}->{r.intervals} intervals, exact Hessian)",
            "status": r.status, "iterations": f"{r.iterations} ({' + '.join(map(str, r.stage_iterations))})",
            "objective": r.objective, "T": plan.T, "build": r.build_seconds, "solve": r.solve_seconds,
            "error": ver.position_error, "total": total}, plan, ver


def antenna_vibration(plan) -> list:
    """Full-antenna re-simulation of (c)'s optimized input and of the cosine baseline (the
    reduced spec's own input), V_in = 0 after T: rows of residual vibration figures."""
    full = emdyn.load(ROOT / "specs" / f"{ANTENNA_FULL}.yaml")
    sim = emdyn.compile(full)
    te = np.linspace(0.0, plan.T + SETTLE, 2001)
    k = int(np.searchsorted(te, plan.T))
    out = []
    for name, signal in (("optimized (emdyn)", plan.input_signals()["m2"]),
                         ("plain cosine 1.187 cos(pi t / 3 s) V", plan.model.inputs[1].signal)):
        res = sim.simulate(plan.T + SETTLE, t_eval=te, inputs={"m2": signal}, rtol=1e-10, atol=1e-12)
        E = residual_vibration(full, res, t_from=plan.T)[1]
        out.append({"input": name, "q": np.degrees(res["hinge2.q"][k]),
                    "drift": np.degrees(np.ptp(res["hinge2.q"][k:])),
                    "E_T": E[0], "E_mean": E.mean(), "vmax": float(np.max(np.abs(res["m2.vin"])))})
    return out


def vibration_table(rows) -> str:
    out = ["| input on the full antenna (61 DOF) | hinge2 at T [deg] | hinge2 drift after T [deg] | "
           f"E_vib(T) [J] | mean E_vib over {SETTLE:g} s after T [J] | max \\|V_in\\| [V] |",
           "|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['input']} | {r['q']:.4f} | {r['drift']:.3g} | {r['E_T']:.3g} | {r['E_mean']:.3g} | "
                   f"{r['vmax']:.3g} |")
    return "\n".join(out)


def table(rows) -> str:
    out = ["| task | method | IPOPT status | iterations | objective | T [s] | build [s] | solve [s] | "
           "re-simulation error [rad] |", "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for task, r in rows:
        out.append(f"| {task} | {r['method']} | {r['status']} | {r['iterations']} | {r['objective']:.6g} | "
                   f"{r['T']:.4f} | {r['build']:.2f} | {r['solve']:.2f} | {r['error']:.2e} |")
    return "\n".join(out)


def write_section(text: str) -> None:
    """Replace only this benchmark's section of benchmarks/README.md (re-read just before)."""
    current = README.read_text(encoding="utf-8") if README.exists() else ""
    block = f"{START}\n{text}\n{END}"
    if START in current and END in current:
        head, rest = current.split(START, 1)
        tail = rest.split(END, 1)[1]
        new = head + block + tail
    else:
        new = current.rstrip("\n") + ("\n\n" if current else "") + block + "\n"
    README.write_text(new, encoding="utf-8")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shooting-intervals", type=int, default=30)
    ap.add_argument("--shooting-max-iter", type=int, default=200)
    ap.add_argument("--no-readme", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for name in TASKS:
        task = load_task(ROOT / "specs" / f"{name}.yaml")
        print(f"{name}: emdyn collocation ...", flush=True)
        row, plan, ver = emdyn_row(task)
        rows.append((name, row))
        print(f"  {plan.report}\n  verification error {ver.position_error:.3g} rad", flush=True)
        print(f"{name}: CasADi integrator multiple shooting ...", flush=True)
        ms = multiple_shooting(task, args.shooting_intervals, args.shooting_max_iter)
        rows.append((name, ms))
        print(f"  {ms}", flush=True)
    task = load_task(ROOT / "specs" / f"{ANTENNA_TASK}.yaml")
    print(f"{task.name}: emdyn collocation ...", flush=True)
    row, plan, ver = emdyn_row(task)
    rows.append((task.name, row))
    print(f"  {plan.report}\n  verification error {ver.position_error:.3g} rad", flush=True)
    vib = antenna_vibration(plan)
    text = table(rows)
    print(text)
    print(vibration_table(vib))
    import casadi

    header = (f"## Optimal input design (`python benchmarks/bench_optimize.py`)\n\n"
              f"- {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; casadi {casadi.__version__} "
              f"(IPOPT, MUMPS); one run, wall times\n"
              f"- re-simulation error: largest |q_optimizer - q_C BDF| [rad] over the method's own grid points, "
              f"inputs as piecewise-linear tables, rtol {VERIFY_RTOL:g}\n"
              f"- emdyn's solve time sums all IPOPT runs (friction continuation + refined grids); build is "
              f"CasADi's NLP construction (SX expansion of the Hessian). Multiple shooting imposes limits only "
              f"at its {args.shooting_intervals + 1} nodes and stops at {args.shooting_max_iter} iterations or "
              f"{WALL_LIMIT:g} s.\n"
              f"- antenna_slew (c) is solved on specs/antenna_slew.yaml, the exact in-plane part of the antenna "
              f"(46 states), with an unexpanded NLP (`solver: {{expand: false}}`) and without multiple shooting "
              f"(L-BFGS, minutes on robot3's 9 states; not attempted); its re-simulation error is against that "
              f"model. Below, its input and the plain cosine are "
              f"re-simulated on the full specs/antenna.yaml (125 states) with V_in = 0 after T; E_vib is the "
              f"vibration energy apart from rigid motion (emdyn/optimization/vibration.py).\n")
    if not args.no_readme:
        write_section(header + "\n" + text + "\n\n" + vibration_table(vib))
        print(f"wrote {README}")


if __name__ == "__main__":
    main()
