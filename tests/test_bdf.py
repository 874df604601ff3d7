"""Tests of the C BDF integrator emdyn/runtime/bdf.c.

The integrator and the test problems of tests/c/bdf_harness.c are compiled
once per session into a shared library and driven through ctypes.  Every test
asserts numbers against exact solutions or literature values.
"""

from __future__ import annotations

import ctypes as C
import subprocess
from pathlib import Path

import numpy as np
import pytest

from emdyn.runtime.binding import BdfOptions, BdfStats

ROOT = Path(__file__).resolve().parents[1]
RUNTIME = ROOT / "emdyn" / "runtime"
HARNESS = ROOT / "tests" / "c" / "bdf_harness.c"

# problem ids of bdf_harness.c
P_SCALAR, P_OSC, P_ROBER, P_PR, P_INIT_LIN, P_INIT_NL, P_SWITCH, P_FAIL, P_SINGULAR, \
    P_LINSYS = range(10)
DIM = {P_SCALAR: 1, P_OSC: 2, P_ROBER: 3, P_PR: 1, P_INIT_LIN: 2, P_INIT_NL: 2,
       P_SWITCH: 2, P_FAIL: 1, P_SINGULAR: 1}

# bdf_status
SUCCESS, TOO_MUCH_WORK, STEP_TOO_SMALL, ERR_TEST_FAILURE, CONV_FAILURE, SINGULAR, \
    CALLBACK_FAILURE, INIT_FAILURE, BAD_INPUT, NO_MEMORY, STOPPED = range(11)


# one mirror of the C structs: the runtime binding's (an ABI check there guards it)
Options = BdfOptions
Stats = BdfStats


def _dptr(a):
    return a.ctypes.data_as(C.POINTER(C.c_double))


def build_library(outdir: Path) -> C.CDLL:
    so = outdir / "libbdf_harness.so"
    cmd = ["cc", "-O2", "-shared", "-fPIC", "-std=c99", "-Wall", "-Wextra", "-Werror",
           "-pedantic", f"-I{RUNTIME}", str(HARNESS), *sorted(str(p) for p in RUNTIME.glob("bdf*.c")),
           "-lm", "-o", str(so)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the BDF harness failed:\n{' '.join(cmd)}\n{proc.stderr}")
    lib = C.CDLL(str(so))
    lib.bdf_default_options.argtypes = [C.POINTER(Options)]
    lib.bdf_default_options.restype = None
    lib.bdf_status_name.argtypes = [C.c_int]
    lib.bdf_status_name.restype = C.c_char_p
    lib.harness_max_seg.restype = C.c_int
    lib.harness_solve.restype = C.c_int
    lib.harness_solve.argtypes = [
        C.c_int, C.POINTER(C.c_double), C.POINTER(Options), C.c_double,
        C.POINTER(C.c_double), C.POINTER(C.c_double), C.c_int, C.POINTER(C.c_double),
        C.POINTER(C.c_double), C.POINTER(C.c_double), C.POINTER(C.c_int),
        C.POINTER(Stats), C.c_char_p, C.c_int, C.POINTER(C.c_double),
        C.POINTER(C.c_int), C.POINTER(C.c_long)]
    return lib


class Result:
    def __init__(self, **kw):
        self.__dict__.update(kw)


def solve(lib, problem, x0, t_out, *, par=(), xd0=None, t0=0.0, rtol=1e-6, atol=1e-10,
          tstops=(), **options) -> Result:
    """Run one harness problem; options are bdf_options fields."""
    n = abs(int(par[0])) if problem == P_LINSYS else DIM[problem]
    opt = Options()
    lib.bdf_default_options(C.byref(opt))
    atol_a = np.ascontiguousarray(np.broadcast_to(np.asarray(atol, float), (n,)))
    opt.rtol = rtol
    opt.atol = atol_a.ctypes.data
    tst = np.ascontiguousarray(tstops, dtype=float)
    if len(tst):
        opt.tstops = tst.ctypes.data
        opt.n_tstops = len(tst)
    for key, val in options.items():
        setattr(opt, key, val)
    p = np.zeros(max(8, len(par)))
    p[:len(par)] = par
    x = np.array(x0, dtype=float)
    xd = np.zeros(n) if xd0 is None else np.array(xd0, dtype=float)
    t_out = np.ascontiguousarray(t_out, dtype=float)
    m = len(t_out)
    x_out = np.full((m, n), np.nan)
    xd_out = np.full((m, n), np.nan)
    n_done = C.c_int(-1)
    st = Stats()
    msg = C.create_string_buffer(1024)
    max_seg = lib.harness_max_seg()
    seg_log = np.zeros((max_seg, 4))
    n_seg = C.c_int(0)
    counts = (C.c_long * 2)()
    status = lib.harness_solve(problem, _dptr(p), C.byref(opt), t0, _dptr(x), _dptr(xd), m,
                               _dptr(t_out), _dptr(x_out), _dptr(xd_out), C.byref(n_done),
                               C.byref(st), msg, len(msg), _dptr(seg_log), C.byref(n_seg),
                               counts)
    return Result(status=status, name=lib.bdf_status_name(status).decode(),
                  msg=msg.value.decode(), x=x, xd=xd, x_out=x_out, xd_out=xd_out,
                  n_done=n_done.value, stats=st, segments=seg_log[:n_seg.value].copy(),
                  n_res=counts[0], n_jac=counts[1])


@pytest.fixture(scope="session")
def lib(tmp_path_factory):
    return build_library(tmp_path_factory.mktemp("bdf"))


W_OSC = 2.0 * np.pi


def osc_exact(t, w=W_OSC):
    t = np.asarray(t, float)
    return np.stack([np.cos(w * t), -w * np.sin(w * t)], axis=-1)


# ---------------------------------------------------------------------------
# 1. convergence order of each fixed order k = 1..5
# ---------------------------------------------------------------------------

def _fixed_error(lib, problem, x0, par, exact, T, k, N):
    """Global error at T with order k and fixed step H = T/N.

    The startup steps are taken at order 1, 2, ... from h_init, which is
    chosen so that the first (order-1) step's local error
    h_init^2 ~ H^(k+1) is one order smaller than the global error studied.
    """
    H = T / N
    h_init = min(H, H * (H / T) ** ((k - 1) / 2))
    r = solve(lib, problem, x0, [T], par=par, rtol=1e-13, atol=1e-13,
              fixed_order=k, fixed_step=H, h_init=h_init)
    assert r.status == SUCCESS, r.msg
    assert r.stats.order_last == k
    assert r.stats.error_test_failures == 0
    return np.max(np.abs(r.x_out[0] - exact))


# step counts per order: large enough to be asymptotic, errors well above roundoff
ORDER_N = {1: [40, 80, 160, 320, 640], 2: [40, 80, 160, 320, 640],
           3: [40, 80, 160, 320, 640], 4: [40, 60, 80, 120, 160],
           5: [40, 60, 80, 120, 160]}


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_convergence_order_scalar(lib, k):
    T = 4.0
    Ns = ORDER_N[k]
    errs = [_fixed_error(lib, P_SCALAR, [1.0], [-1.0], np.exp(-T), T, k, N) for N in Ns]
    p = np.polyfit(np.log(T / np.array(Ns)), np.log(errs), 1)[0]
    assert abs(p - k) < 0.15, (p, errs)   # measured |p - k| <= 0.07


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_convergence_order_oscillator(lib, k):
    T = 1.0
    Ns = [2 * N for N in ORDER_N[k]]
    errs = [_fixed_error(lib, P_OSC, [1.0, 0.0], [W_OSC], osc_exact(T), T, k, N)
            for N in Ns]
    p = np.polyfit(np.log(T / np.array(Ns)), np.log(errs), 1)[0]
    assert abs(p - k) < 0.15, (p, errs)   # measured |p - k| <= 0.07


# ---------------------------------------------------------------------------
# 2. adaptive mode: tolerance proportionality
# ---------------------------------------------------------------------------

def test_adaptive_error_falls_with_rtol(lib):
    t = np.linspace(0.0, 5.0, 101)
    ex = osc_exact(t)
    rtols = 10.0 ** -np.arange(4, 11)
    errs = []
    for rtol in rtols:
        r = solve(lib, P_OSC, [1.0, 0.0], t, par=[W_OSC], rtol=rtol, atol=1e-3 * rtol)
        assert r.status == SUCCESS, r.msg
        errs.append(np.max(np.abs(r.x_out - ex) / np.array([1.0, W_OSC])))
    errs = np.array(errs)
    slope = np.polyfit(np.log(rtols), np.log(errs), 1)[0]
    assert 0.75 < slope < 1.2, (slope, errs)
    # every two decades of rtol buy at least one decade of accuracy
    assert np.all(errs[:-2] / errs[2:] > 10.0), errs
    # relative global error at rtol 1e-8 over 5 periods
    assert errs[4] < 1e-6, errs


def test_adaptive_scalar_decay(lib):
    t = np.linspace(0.0, 2.0, 21)
    r = solve(lib, P_SCALAR, [1.0], t, par=[-1.0], rtol=1e-8, atol=1e-14)
    assert r.status == SUCCESS, r.msg
    rel = np.abs(r.x_out[:, 0] - np.exp(-t)) / np.exp(-t)
    assert rel.max() < 1e-6, rel.max()
    assert r.stats.t_reached == 2.0
    assert r.x[0] == pytest.approx(np.exp(-2.0), rel=1e-6)


# ---------------------------------------------------------------------------
# 3. stiff problems
# ---------------------------------------------------------------------------

# Robertson at t = 40: computed with scipy Radau (ODE form, rtol 1e-12,
# atol 1e-16); agrees with the values 0.7158271, 9.185535e-6, 0.2841638
# printed by the DASSL/IDA Robertson examples.
ROBER_T40 = np.array([7.158270687193e-01, 9.185534764e-06, 2.841637457460e-01])


def test_robertson_dae(lib):
    t = np.array([0.0, 0.4, 4.0, 40.0])
    r = solve(lib, P_ROBER, [1.0, 0.0, 0.0], t, rtol=1e-6, atol=[1e-8, 1e-12, 1e-8])
    assert r.status == SUCCESS, r.msg
    rel = np.abs(r.x_out[-1] - ROBER_T40) / ROBER_T40
    assert rel.max() < 1e-4, rel
    # the algebraic row holds at every output
    assert np.abs(r.x_out.sum(axis=1) - 1.0).max() < 1e-12
    assert r.stats.steps < 400, r.stats.steps


def test_stiff_linear_step_budget(lib):
    """x' = lam (x - cos t) - sin t, lam = -1e6: an explicit method needs
    h < 2/|lam| = 2e-6, i.e. > 5e6 steps on [0, 10]."""
    lam = -1e6
    t = np.linspace(0.0, 10.0, 11)
    r = solve(lib, P_PR, [2.0], t, par=[lam], rtol=1e-6, atol=1e-6)
    assert r.status == SUCCESS, r.msg
    ex = np.cos(t) + np.exp(lam * t)
    assert np.abs(r.x_out[:, 0] - ex).max() < 1e-5
    assert r.stats.steps < 300, r.stats.steps     # measured 241 (~100 in the transient)
    assert r.stats.h_last > 1e-2


def _robertson_reference():
    from scipy.integrate import solve_ivp

    def f(t, y):
        return [-0.04 * y[0] + 1e4 * y[1] * y[2],
                0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] ** 2,
                3e7 * y[1] ** 2]

    s = solve_ivp(f, [0, 40], [1.0, 0.0, 0.0], method="Radau", rtol=1e-12, atol=1e-16)
    return s.y[:, -1]


def test_robertson_reference_values():
    assert np.allclose(_robertson_reference(), ROBER_T40, rtol=1e-8)


def test_linear_system_needs_pivoting(lib):
    """xd = A x, n = 12, A = V D V^-1 non-symmetric with eigenvalues from -1
    to -1e4: exercises the dense LU with row interchanges."""
    from scipy.linalg import expm

    rng = np.random.default_rng(7)
    n = 12
    V = rng.normal(size=(n, n))
    A = V @ np.diag(-np.logspace(0, 4, n)) @ np.linalg.inv(V)
    x0 = rng.normal(size=n)
    t = np.array([0.0, 0.5, 1.0])
    par = np.concatenate([[n], A.ravel(order="F")])
    r = solve(lib, P_LINSYS, x0, t, par=par, rtol=1e-8, atol=1e-10)
    assert r.status == SUCCESS, r.msg
    ex = np.array([expm(A * ti) @ x0 for ti in t])
    assert np.abs(r.x_out - ex).max() < 1e-6 * np.abs(x0).max()
    # measured 769; scipy's BDF needs 554 steps for the same tolerances
    assert r.stats.steps < 1000


def test_linear_system_needs_row_interchanges(lib):
    """The same kind of system with its equations in reverse order and a zero
    anti-diagonal in A: every diagonal entry of the Newton matrix is then exactly zero,
    so the LU without row interchanges would stop at the first pivot."""
    from scipy.linalg import expm

    rng = np.random.default_rng(11)
    n = 12
    A = -np.diag(np.logspace(0, 4, n)) + 0.3 * rng.normal(size=(n, n))
    A[np.arange(n)[::-1], np.arange(n)] = 0.0  # row n-1-i of column i: the reversed diagonal
    np.fill_diagonal(A, -np.logspace(0, 4, n))
    assert np.all(np.linalg.eigvals(A).real < 0)
    x0 = rng.normal(size=n)
    t = np.array([0.0, 0.5, 1.0])
    par = np.concatenate([[-n], A.ravel(order="F")])
    r = solve(lib, P_LINSYS, x0, t, par=par, rtol=1e-8, atol=1e-10)
    assert r.status == SUCCESS, r.msg
    ex = np.array([expm(A * ti) @ x0 for ti in t])
    assert np.abs(r.x_out - ex).max() < 1e-6 * np.abs(x0).max()


# ---------------------------------------------------------------------------
# 4. consistent initialisation
# ---------------------------------------------------------------------------

def test_init_linear_dae(lib):
    # xd0 = -x0 + x1, 0 = x1 - 2 x0 - 1: consistent x1 = 3, xd0 = 2 for x0 = 1
    t = np.array([0.0, 1.0])
    r = solve(lib, P_INIT_LIN, [1.0, 7.0], t, xd0=[-3.0, 5.0], rtol=1e-8, atol=1e-10)
    assert r.status == SUCCESS, r.msg
    np.testing.assert_allclose(r.x_out[0], [1.0, 3.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.xd_out[0], [2.0, 0.0], rtol=0, atol=1e-12)
    x0 = 2.0 * np.e - 1.0          # x0(t) = 2 e^t - 1
    np.testing.assert_allclose(r.x_out[1], [x0, 2 * x0 + 1], rtol=1e-6)


def test_init_nonlinear_dae(lib):
    # xd0 = -x0 x1, 0 = exp(x1) - x0 - 2; from the far guess x1 = 5
    r = solve(lib, P_INIT_NL, [1.0, 5.0], [0.0, 0.5], xd0=[10.0, 1.0], rtol=1e-8, atol=1e-10)
    assert r.status == SUCCESS, r.msg
    np.testing.assert_allclose(r.x_out[0], [1.0, np.log(3.0)], rtol=1e-10)
    np.testing.assert_allclose(r.xd_out[0], [-np.log(3.0), 0.0], atol=1e-10)
    # the algebraic constraint holds later on too
    assert abs(np.exp(r.x_out[1, 1]) - r.x_out[1, 0] - 2.0) < 1e-8


def test_skip_init_keeps_given_values(lib):
    r = solve(lib, P_INIT_LIN, [1.0, 3.0], [0.0, 0.1], xd0=[2.0, 0.0], skip_init=1)
    assert r.status == SUCCESS, r.msg
    assert list(r.x_out[0]) == [1.0, 3.0] and list(r.xd_out[0]) == [2.0, 0.0]
    assert r.n_jac == r.stats.factorizations     # no initialisation Jacobians


def test_init_failure_reports_time(lib):
    # exp(x1) = x0 + 2 < 0 has no solution
    r = solve(lib, P_INIT_NL, [-2.5, 0.0], [0.0, 1.0], xd0=[0.5, 0.25], t0=0.0)
    assert r.status == INIT_FAILURE, r.msg
    assert "t = 0" in r.msg and "initialisation" in r.msg
    assert r.n_done == 0
    # the state handed back is the one before the failed attempt
    assert list(r.x) == [-2.5, 0.0] and list(r.xd) == [0.5, 0.25]
    # singular initialisation Jacobian (dF/dxd = 0)
    r = solve(lib, P_SINGULAR, [1.0], [0.0, 1.0])
    assert r.status == INIT_FAILURE and "singular" in r.msg, r.msg


# ---------------------------------------------------------------------------
# 5. discontinuity at a tstop
# ---------------------------------------------------------------------------

def _switch_exact(t):
    t = np.asarray(t, float)
    after = 0.5 - 2.0 * (t - 0.5) + (t ** 2 - 0.25) / 2.0
    x = np.where(t <= 0.5, t, after)
    z = np.where(t <= 0.5, 1.0, -2.0 + t)
    return x, z


def test_discontinuity_restart(lib):
    # xd = z, 0 = z - u(t); u = 1 on [0, 0.5], u = -2 + t on [0.5, 2]
    t = np.array([0.0, 0.2, 0.5, 0.7, 1.3, 2.0])
    r = solve(lib, P_SWITCH, [0.0, 0.0], t, par=[0.5, 1.0, 0.0, -2.0, 1.0],
              tstops=[0.5], rtol=1e-6, atol=1e-9)
    assert r.status == SUCCESS, r.msg
    x, z = _switch_exact(t)
    np.testing.assert_allclose(r.x_out[:, 0], x, rtol=0, atol=2e-6)
    np.testing.assert_allclose(r.x_out[:, 1], z, rtol=0, atol=1e-9)
    # output at the tstop is the left limit; derivative jumps from 1
    assert r.xd_out[2, 0] == pytest.approx(1.0, abs=1e-9)
    # segments: exactly [0, .5] and [.5, 2]; no residual call outside them;
    # the first segment's last residual call is at 0.5 exactly (landing), the
    # second starts with the re-initialisation at 0.5
    seg = r.segments
    assert seg.shape[0] == 2
    assert list(seg[0, :2]) == [0.0, 0.5] and list(seg[1, :2]) == [0.5, 2.0]
    assert seg[0, 2] == 0.0 and seg[0, 3] == 0.5
    assert seg[1, 2] == 0.5 and seg[1, 3] == 2.0
    assert r.stats.restarts == 1
    assert r.stats.t_reached == 2.0


def test_many_tstops_and_ignored_ones(lib):
    # tstops outside (t0, t_end) are ignored; x' = -x is smooth anyway
    stops = [-1.0, 0.0, 0.3, 0.6, 0.9, 1.0, 5.0]
    r = solve(lib, P_SCALAR, [1.0], [0.0, 0.45, 1.0], par=[-1.0], tstops=stops,
              rtol=1e-8, atol=1e-12)
    assert r.status == SUCCESS, r.msg
    assert [tuple(s) for s in r.segments[:, :2]] == [(0.0, 0.3), (0.3, 0.6), (0.6, 0.9),
                                                     (0.9, 1.0)]
    assert r.stats.restarts == 3
    np.testing.assert_allclose(r.x_out[:, 0], np.exp(-np.array([0.0, 0.45, 1.0])), rtol=1e-6)


# ---------------------------------------------------------------------------
# 6. dense output
# ---------------------------------------------------------------------------

def test_dense_output(lib):
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0.0, 3.0, 300))
    t = np.concatenate([[0.0], t, [3.0]])
    r = solve(lib, P_OSC, [1.0, 0.0], t, par=[W_OSC], rtol=1e-8, atol=1e-11)
    assert r.status == SUCCESS, r.msg
    # outputs are interpolated: they do not change the step sequence
    r1 = solve(lib, P_OSC, [1.0, 0.0], [3.0], par=[W_OSC], rtol=1e-8, atol=1e-11)
    assert r1.stats.steps == r.stats.steps and np.array_equal(r1.x, r.x)
    ex = osc_exact(t)
    err_x = np.abs(r.x_out - ex) / np.array([1.0, W_OSC])
    assert err_x.max() < 1e-6, err_x.max()
    # xd of the interpolant: xd_out[:, 0] must be x1, xd_out[:, 1] = -w^2 x0
    exd = np.stack([ex[:, 1], -W_OSC ** 2 * ex[:, 0]], axis=1)
    err_xd = np.abs(r.xd_out - exd) / np.array([W_OSC, W_OSC ** 2])
    assert err_xd.max() < 1e-5, err_xd.max()


def test_duplicate_output_times(lib):
    t = [0.0, 0.0, 0.5, 0.5, 1.0]
    r = solve(lib, P_SCALAR, [1.0], t, par=[-1.0], rtol=1e-8, atol=1e-12)
    assert r.status == SUCCESS and r.n_done == 5
    assert r.x_out[0, 0] == r.x_out[1, 0] == 1.0 and r.x_out[2, 0] == r.x_out[3, 0]


# ---------------------------------------------------------------------------
# 7. failure paths
# ---------------------------------------------------------------------------

def test_newton_callback_failure_after_t1(lib):
    t = [0.0, 0.5, 1.5]
    r = solve(lib, P_FAIL, [1.0], t, par=[1.0, 2.0], rtol=1e-6, atol=1e-10)
    assert r.status in (CALLBACK_FAILURE, STEP_TOO_SMALL), r.msg
    assert "t = " in r.msg and "newton callback" in r.msg, r.msg
    # the old matrix is reused past t = 1 until a refresh is needed
    assert r.n_done == 2 and 0.5 < r.stats.t_reached < 1.5


@pytest.mark.parametrize("mode", [0.0, 1.0], ids=["nonzero-return", "nan"])
def test_residual_failure_after_t1(lib, mode):
    t = [0.0, 0.25, 0.5, 0.75, 1.5, 2.0]
    r = solve(lib, P_FAIL, [1.0], t, par=[1.0, mode], rtol=1e-6, atol=1e-10)
    assert r.status in (CALLBACK_FAILURE, STEP_TOO_SMALL), r.msg
    assert "t = " in r.msg and "residual" in r.msg, r.msg
    assert r.n_done == 4
    np.testing.assert_allclose(r.x_out[:4, 0], np.exp(-np.array(t[:4])), rtol=1e-5)
    assert np.isnan(r.x_out[4:]).all()            # nothing written after
    assert 0.99 < r.stats.t_reached <= 1.0
    assert r.x[0] == pytest.approx(np.exp(-r.stats.t_reached), rel=1e-5)
    t_msg = float(r.msg.split("t = ")[1].split()[0])
    assert abs(t_msg - r.stats.t_reached) < 1e-9


def test_max_steps(lib):
    t = np.linspace(0.0, 100.0, 11)
    r = solve(lib, P_OSC, [1.0, 0.0], t, par=[W_OSC], rtol=1e-6, atol=1e-9, max_steps=50)
    assert r.status == TOO_MUCH_WORK, r.msg
    assert r.stats.steps == 50
    assert "t = " in r.msg and "max_steps" in r.msg
    assert r.n_done == int(np.sum(t <= r.stats.t_reached))
    assert 0 < r.stats.t_reached < 100.0


def test_singular_newton_matrix(lib):
    r = solve(lib, P_SINGULAR, [1.0], [0.0, 1.0], skip_init=1)
    assert r.status == SINGULAR, r.msg
    assert "t = 0" in r.msg and "singular" in r.msg
    assert r.n_done == 1 and r.x_out[0, 0] == 1.0
    assert r.stats.steps == 0 and r.stats.newton_failures == 10


@pytest.mark.parametrize("override", [
    {"rtol": 0.0}, {"atol": 0.0}, {"max_order": 6}, {"fixed_order": 3, "max_order": 2},
    {"tstops": [0.5, 0.5]}, {"max_steps": 0}, {"h_max": -1.0}])
def test_bad_input(lib, override):
    kw = {"rtol": 1e-6, "atol": 1e-10}
    kw.update(override)
    r = solve(lib, P_SCALAR, [1.0], [0.0, 1.0], par=[-1.0], **kw)
    assert r.status == BAD_INPUT, r.msg
    assert r.msg.startswith("bad input") and r.n_done == 0
    assert r.n_res == 0


def test_bad_output_times(lib):
    r = solve(lib, P_SCALAR, [1.0], [0.0, 1.0, 0.5], par=[-1.0])
    assert r.status == BAD_INPUT and "t_out" in r.msg
    r = solve(lib, P_SCALAR, [1.0], [0.5, 1.0], par=[-1.0], t0=1.0)
    assert r.status == BAD_INPUT and "t_out" in r.msg


def test_end_equals_start(lib):
    r = solve(lib, P_INIT_LIN, [1.0, 0.0], [0.0, 0.0])
    assert r.status == SUCCESS and r.n_done == 2 and r.stats.steps == 0
    np.testing.assert_allclose(r.x_out, [[1.0, 3.0]] * 2, atol=1e-12)


def test_h_max_and_max_order(lib):
    r = solve(lib, P_OSC, [1.0, 0.0], [2.0], par=[W_OSC], rtol=1e-4, atol=1e-7, h_max=0.01)
    assert r.status == SUCCESS and r.stats.steps >= 200 and r.stats.h_last <= 0.01
    r = solve(lib, P_OSC, [1.0, 0.0], [2.0], par=[W_OSC], rtol=1e-8, atol=1e-11)
    assert r.stats.order_last == 5        # smooth problem, tight tolerance
    r2 = solve(lib, P_OSC, [1.0, 0.0], [2.0], par=[W_OSC], rtol=1e-8, atol=1e-11,
               max_order=2)
    assert r2.status == SUCCESS and r2.stats.order_last <= 2
    assert r2.stats.steps > 3 * r.stats.steps
    # error per step is controlled, so the global error on this undamped
    # problem grows like (steps * rtol): BDF2 needs ~10^4 steps here
    err2 = np.abs(r2.x_out[0] - osc_exact(2.0)) / np.array([1.0, W_OSC])
    assert err2.max() < r2.stats.steps * 1e-8


def test_error_mask_with_algebraic_component(lib):
    # default: the algebraic x1 is not in the error test; mask all ones adds it
    t = [0.0, 1.0]
    r0 = solve(lib, P_INIT_NL, [1.0, 1.0], t, rtol=1e-8, atol=1e-10)
    r1 = solve(lib, P_INIT_NL, [1.0, 1.0], t, par=[0, 0, 0, 0, 0, 0, 0, 1], rtol=1e-8,
               atol=1e-10)
    assert r0.status == SUCCESS and r1.status == SUCCESS
    assert r0.stats.steps != r1.stats.steps
    for r in (r0, r1):
        assert abs(np.exp(r.x_out[1, 1]) - r.x_out[1, 0] - 2.0) < 1e-8


def test_status_names(lib):
    assert lib.bdf_status_name(SINGULAR) == b"BDF_SINGULAR"
    assert lib.bdf_status_name(99) == b"BDF_UNKNOWN"


# ---------------------------------------------------------------------------
# 8. counters
# ---------------------------------------------------------------------------

def test_counters_and_matrix_reuse(lib):
    t = np.linspace(0.0, 10.0, 11)
    r = solve(lib, P_OSC, [1.0, 0.0], t, par=[W_OSC], rtol=1e-6, atol=1e-9)
    assert r.status == SUCCESS, r.msg
    s = r.stats
    assert s.steps > 100
    assert s.residual_evals == r.n_res and s.newton_evals == r.n_jac
    assert s.factorizations <= s.newton_evals
    assert s.newton_iters >= s.steps
    assert s.residual_evals >= s.newton_iters
    # linear problem: modified Newton reuses the matrix over many steps
    assert s.factorizations < s.steps / 2, (s.factorizations, s.steps)
    assert s.residual_evals < 3 * (s.steps + s.error_test_failures + s.newton_failures) + 10
    assert s.restarts == 0 and s.t_reached == 10.0
    assert 1 <= s.order_last <= 5 and s.h_last > 0


def test_fixed_order_in_adaptive_mode(lib):
    t = np.linspace(0.0, 2.0, 5)
    r = solve(lib, P_OSC, [1.0, 0.0], t, par=[W_OSC], rtol=1e-7, atol=1e-10, fixed_order=3)
    assert r.status == SUCCESS, r.msg
    assert r.stats.order_last == 3
    err = np.abs(r.x_out - osc_exact(t)) / np.array([1.0, W_OSC])
    assert err.max() < r.stats.steps * 1e-7
