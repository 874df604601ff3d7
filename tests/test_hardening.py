"""Faults an adversarial review found in running and writing results (issue 18), each with
the test that shows it fixed: silent wrong grids, lost files, writable results, conflicting
overrides, raw errors of the numeric helpers, unbounded arguments."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys

import numpy as np
import pytest

import emdyn
from emdyn.cli.main import main

from conftest import SPECS


def test_an_integer_dt_gives_the_times_asked_for(compiled):
    """simulate(2.5, dt=1) returned t = [0 1 2 2] (int64) and stopped at 2 s with
    BDF_SUCCESS; dt=True gave [0 0]."""
    sim = compiled("pendulum")
    res = sim.simulate(2.5, dt=1)
    assert res.t.dtype == float and list(res.t) == [0.0, 1.0, 2.0, 2.5]
    assert res.solver.stats["t_reached"] == 2.5
    assert list(sim.simulate(3, dt=1).t) == [0.0, 1.0, 2.0, 3.0]
    for bad in (True, "1", None.__class__):
        with pytest.raises(TypeError, match="`dt` must be a number of seconds"):
            sim.simulate(2.5, dt=bad)
    with pytest.raises(TypeError, match="`t_end` must be a number of seconds"):
        sim.simulate(True)


def test_t_eval_is_checked_and_bounded(compiled, monkeypatch):
    """t_eval = [0, nan] blamed an input's window; t_eval had no size cap (20 M times were
    accepted, 1.3 GB) while a dt grid was capped."""
    import emdyn.sim.options as options

    sim = compiled("pendulum")
    with pytest.raises(ValueError, match=r"`t_eval`\[1\] = nan is not a finite time"):
        sim.simulate(1.0, t_eval=[0.0, float("nan")])
    with pytest.raises(ValueError, match="`t_eval` starts at -1.0 s"):
        sim.simulate(1.0, t_eval=[-1.0, 0.5])
    with pytest.raises(ValueError, match="give `dt` or `t_eval`, not both"):
        sim.simulate(1.0, dt=0.1, t_eval=[0.5])
    monkeypatch.setattr(options, "MAX_OUTPUT_TIMES", 100)
    with pytest.raises(ValueError, match="`t_eval` has 102 output times; at most 101"):
        sim.simulate(1.0, t_eval=np.linspace(0, 1, 102))
    with pytest.raises(ValueError, match="`t_eval` has 102 output times; at most 101"):
        sim.closed_loop(lambda t, s: [0.0], 0.1, 1.0, t_eval=np.linspace(0, 1, 102))


def test_result_arrays_are_read_only(compiled):
    """res.x was writable, and the outputs are computed from it on their first read: an
    edit changed the outputs."""
    res = compiled("pendulum").simulate(0.2, dt=0.05)
    for name in ("t", "x", "xd"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(res, name)[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        res.y[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        res["pivot.q"][0] = 1.0


@pytest.mark.parametrize("params, message", [
    ({"m1.gear": 60, "motors.m1.gear": 70}, "parameter 'motors.m1.gear' is given twice, as 'm1.gear' and as "
                                             "'motors.m1.gear'"),
    ({1: 2}, r"a parameter is named by text \('motors.m1.gear' or 'm1.gear'\), got 1"),
    ({"m1.gear": "60"}, "parameter 'm1.gear' must be a number"),
    ({"m1.gear": 10**400}, "parameter 'm1.gear' = 1000.* is beyond the range of numbers"),
])
def test_overrides_are_one_value_per_parameter(compiled, params, message):
    """Two names of one parameter took the last silently; a non-text key was a str-concat
    TypeError, a 400-digit int an OverflowError."""
    with pytest.raises((ValueError, TypeError), match=message):
        compiled("pendulum").simulate(0.1, params=params)


def test_conflicting_sets_on_the_command_line_are_refused(capsys):
    assert main(["simulate", str(SPECS / "pendulum.yaml"), "--t-end", "0.1", "--set", "m1.gear=60",
                 "--set", "motors.m1.gear=70"]) == 2
    assert "--set motors.m1.gear=70: motors.m1.gear is set twice" in capsys.readouterr().err


@pytest.mark.parametrize("call, message", [
    (lambda m: m.inverse_dynamics([0.0, 0.0], [0.0] * 3, [0.0] * 3),
     r"`q` has 2 entries; 'robot3' has 3 joint coordinates \(j1.q, j2.q, j3.q\)"),
    (lambda m: m.mass_matrix([1.0]), "`q` has 1 entries"),
    (lambda m: m.initial_state(x0=[1, 2]), "`x0` has 2 entries; 'robot3' has 9 states"),
    (lambda m: m.forward_kinematics([]), "`q` has 0 entries"),
    (lambda m: m.inverse_dynamics([0.0, 0.0, np.nan], [0.0] * 3, [0.0] * 3), r"`q` is not finite at j3.q \(nan\)"),
    (lambda m: emdyn.equilibrium(m, np.full(9, 1e300)), "x_guess is beyond any mechanism at j1.q"),
])
def test_the_numeric_helpers_name_a_wrong_argument(call, message):
    """A wrong length reached CasADi as a RuntimeError, an empty q gave the q = 0 pose, and
    equilibrium() from 1e300 printed LAPACK's DLASCL message and raised LinAlgError."""
    model = emdyn.load(SPECS / "robot3.yaml")
    with pytest.raises(ValueError, match=message):
        call(model)


def test_a_negative_constraint_tolerance_is_refused_by_the_closed_loop_too(compiled):
    """simulate() refused it; closed_loop() dropped it on a loop-free model."""
    with pytest.raises(ValueError, match="`constraint_tol` must be a finite number >= 0"):
        compiled("pendulum").closed_loop(lambda t, s: [0.0], 0.01, 0.1, constraint_tol=-1.0)


@pytest.mark.parametrize("stop", [KeyboardInterrupt, SystemExit, GeneratorExit])
def test_a_controller_that_asks_to_stop_stops_the_loop(compiled, stop):
    """A request to stop (not a failure of the controller) propagates unchanged."""
    def controller(t, state):
        if t > 0.02:
            raise stop
        return [1.0]

    with pytest.raises(stop):
        compiled("pendulum").closed_loop(controller, 0.01, 0.1)


def _limited_write(code: str, path, limit_bytes: int) -> subprocess.CompletedProcess:
    """Run ``code`` in a child whose files may not grow past ``limit_bytes`` (ulimit -f)."""
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return subprocess.run([sys.executable, "-c", code], preexec_fn=limit, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PATH": "/usr/bin:/bin"})


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".png"])
def test_a_failed_write_leaves_the_earlier_file_whole(tmp_path, suffix):
    """CSV, NPZ and PNG were written in place: a write that failed partway (a full disk,
    ulimit -f) left a truncated file where the good result was (361 kB -> 102 kB CSV, a
    BadZipFile NPZ). Now each is written beside and renamed, and a failure leaves nothing."""
    out = tmp_path / f"result{suffix}"
    code = (f"import emdyn\nfrom emdyn.viz import plot_result\n"
            f"res = emdyn.compile(emdyn.load({str(SPECS / 'robot3.yaml')!r})).simulate(3.0, dt=0.001)\n"
            f"path = {str(out)!r}\n"
            f"res.to_csv(path) if path.endswith('.csv') else res.to_npz(path) if path.endswith('.npz') else "
            f"plot_result(res, path=path)\n")
    good = _limited_write(code, out, 1 << 30)
    assert good.returncode == 0, good.stderr
    before = out.read_bytes()
    assert len(before) > 20_000
    failed = _limited_write(code.replace("dt=0.001", "dt=0.0005"), out, len(before) // 2)
    assert failed.returncode != 0  # the limit stopped the bigger write (SIGXFSZ or an OSError)
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no temporary left behind


def test_a_csv_is_written_in_blocks(compiled, tmp_path, monkeypatch):
    """to_csv built the whole text in memory (4 M rows: a 1.46 GB file at 4.2 GB peak); it
    formats CSV_BLOCK_ROWS rows at a time, and the file is the same as the text."""
    import emdyn.sim.result as result_module

    res = compiled("pendulum").simulate(1.0, dt=0.001)
    monkeypatch.setattr(result_module, "CSV_BLOCK_ROWS", 7)  # many blocks, one short
    res.to_csv(tmp_path / "blocks.csv")
    monkeypatch.setattr(result_module, "CSV_BLOCK_ROWS", 10**6)
    assert (tmp_path / "blocks.csv").read_text() == res.to_csv()


@pytest.mark.parametrize("where", ["emdyn.sim.simulator.build_model", "emdyn.sim.result.Result.to_csv"])
def test_ctrl_c_while_compiling_or_writing_is_one_line_and_status_130(where, monkeypatch, capsys, tmp_path):
    """Ctrl-C during a compile or a CSV write was a traceback and death by SIGINT (during
    the integration it was already clean); the output file is left as it was."""
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(where, interrupted)
    out = tmp_path / "r.csv"
    out.write_text("earlier\n")
    assert main(["simulate", str(SPECS / "pendulum.yaml"), "--t-end", "0.1", "--out", str(out)]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "emdyn: interrupted (Ctrl-C); no file half written"
    assert out.read_text() == "earlier\n"


def _tamper_library(entry_folder, how: str, tmp_path):
    """Tamper with a cache entry's library or manifest (``how``)."""
    import json

    lib = next(entry_folder.glob("lib*.so"))
    manifest = entry_folder / "manifest.json"
    if how == "fifo":
        lib.unlink()
        os.mkfifo(lib)
    elif how == "symlink":
        lib.unlink()
        lib.symlink_to("/dev/zero")
    elif how == "library folder":
        lib.unlink()
        lib.mkdir()
    elif how == "manifest folder":
        manifest.unlink()
        manifest.mkdir()
    elif how == "command":
        data = json.loads(manifest.read_text())
        data["command"] = 5
        manifest.write_text(json.dumps(data))
    elif how == "foreign":  # a valid library of another program, its digest forged into the manifest
        from emdyn.codegen.cache import file_sha256

        source = tmp_path / "foreign.c"
        source.write_text("int foreign_function(void) { return 42; }\n")
        subprocess.run(["cc", "-shared", "-fPIC", "-o", str(lib), str(source)], check=True)
        data = json.loads(manifest.read_text())
        data["library_sha256"] = file_sha256(lib)
        manifest.write_text(json.dumps(data))


@pytest.mark.parametrize("how", ["fifo", "symlink", "library folder", "manifest folder", "command", "foreign"])
def test_a_tampered_cache_entry_is_rebuilt(tmp_path, how):
    """A .so replaced by a FIFO or a symlink to /dev/zero hung the checksum; a manifest with
    "command": 5 was a TypeError; a foreign library with a matching checksum a raw
    ValueError/AttributeError on a missing symbol; an entry whose manifest or .so was a
    folder was never repaired. Each is now found invalid (or fails to load as emdyn's), and
    compiled again in place: the next simulation runs."""
    cache = tmp_path / "cache"
    model = emdyn.load(SPECS / "pendulum.yaml")
    first = emdyn.compile(model, cache_dir=cache)
    expected = first.simulate(0.2, dt=0.1).x
    _tamper_library(first.build.path.parent, how, tmp_path)
    # in another process, as a later run would meet it (this one has the real library open)
    code = ("import emdyn, json\n"
            f"m = emdyn.load({str(SPECS / 'pendulum.yaml')!r})\n"
            f"s = emdyn.compile(m, cache_dir={str(cache)!r})\n"
            "print(s.build.cache_hit, json.dumps(s.simulate(0.2, dt=0.1).x.tolist()))\n"
            f"print(emdyn.compile(m, cache_dir={str(cache)!r}).build.cache_hit)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    first_line, second_line = out.stdout.splitlines()
    hit, x = first_line.split(" ", 1)
    assert hit == "False" and second_line == "True"  # compiled again, then a valid entry for the next one
    np.testing.assert_array_equal(np.array(json.loads(x)), expected)


def test_the_step_floor_follows_the_time_not_the_horizon(compiled):
    """h_min was 4 eps max(|t|, |t_end|): a run to 1e8 s had h_min = 8.9e-8 s everywhere and
    failed at robot3's input step at 2 s (BDF_STEP_TOO_SMALL). It is 4 eps |t| at the step."""
    sim = compiled("robot3")
    long = sim.simulate(1e8, t_eval=[0.0, 2.5, 3.0, 1e8], max_steps=10**7)
    short = sim.simulate(3.0, t_eval=[0.0, 2.5, 3.0])
    np.testing.assert_allclose(long.x[1:3], short.x[1:3], rtol=1e-6, atol=1e-6)
    assert long.t[-1] == 1e8 and long.complete


def test_the_closed_loop_keeps_no_memory_per_sample_beyond_its_result(compiled):
    """closed_loop kept ~1.2 KB per sample (a list of small arrays per interval, and the
    held inputs as step tables of Python floats: 2 M samples took 2.3 GB). The rows are
    written into arrays allocated once, and the output signals are made when read."""
    import tracemalloc

    sim = compiled("motor_inertia")
    sim.closed_loop(lambda t, s: [1.0], 1e-3, 0.01)  # warm: the first call's one-time allocations
    tracemalloc.start()
    try:
        res = sim.closed_loop(lambda t, s: [1.0], 1e-4, 2.0)  # 20 000 samples
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    per_sample = peak / (len(res.t) - 1)
    result = (res.t.nbytes + res.x.nbytes + res.xd.nbytes) / (len(res.t) - 1) + 8  # + the held input
    assert per_sample < 1.5 * result, (per_sample, result)


def test_a_measured_input_logged_at_10_khz_runs_like_its_formula(tmp_path, compiled):
    """A 0.5 Hz sine logged at 10 kHz for 10 s as a table (100 001 rows) stopped with
    BDF_TOO_MUCH_WORK at 4.98 s: every point of a linear table was a restart. Only jumps are
    restarts now; the table takes about the sine's steps and gives its motion."""
    t = np.arange(0.0, 10.0 + 1e-9, 1e-4)
    np.savetxt(tmp_path / "vin.csv", np.column_stack([t, 20 * np.sin(np.pi * t)]), delimiter=",", header="t,vin",
               comments="")
    text = (SPECS / "pendulum.yaml").read_text()
    assert "input: {type: sine, amplitude: 20 V, frequency: 0.5 Hz}" in text
    spec = tmp_path / "logged.yaml"
    spec.write_text(text.replace("input: {type: sine, amplitude: 20 V, frequency: 0.5 Hz}",
                                 "input: {type: table, csv: vin.csv}").replace("name: pendulum", "name: logged"))
    logged = emdyn.compile(emdyn.load(spec)).simulate(10.0, dt=0.01)
    sine = compiled("pendulum").simulate(10.0, dt=0.01)
    assert logged.solver.stats["restarts"] == 0
    assert logged.solver.stats["steps"] < 1.5 * sine.solver.stats["steps"]
    np.testing.assert_allclose(logged["pivot.q"], sine["pivot.q"], atol=2e-5)
    # and the command line can raise the budget when a run needs more
    out = tmp_path / "r.csv"
    assert main(["simulate", str(spec), "--t-end", "10", "--max-steps", "100", "--out", str(out)]) == 1
    assert main(["simulate", str(spec), "--t-end", "10", "--max-steps", "20000", "--out", str(out)]) == 0


def test_a_model_builds_what_it_is_asked_for_and_its_size_is_bounded(tmp_path):
    """emdyn check on a 1000-link chain took 49 s and 2.4 GB, nearly all in the mass matrix's
    Jacobian (O(n^2) entries) built with every model; it is built on first use now (the
    chain's check: 8.8 s, 142 MB). A spec of more than MAX_BODIES bodies is refused."""
    import sys

    sys.path.insert(0, str(SPECS.parent / "benchmarks"))
    from bench_scale import chain_spec

    from emdyn.spec.loader import MAX_BODIES

    spec = tmp_path / "chain.yaml"
    spec.write_text(chain_spec(30))
    model = emdyn.load(spec)
    assert "mass_matrix" not in vars(model.mechanism)
    M = model.mass_matrix(np.zeros(30))
    assert "mass_matrix" in vars(model.mechanism) and M.shape == (30, 30)
    np.testing.assert_allclose(M, M.T, atol=1e-15)
    spec.write_text(chain_spec(MAX_BODIES + 1))
    with pytest.raises(emdyn.SpecError, match=f"bodies: {MAX_BODIES + 1} bodies; at most {MAX_BODIES}"):
        emdyn.load(spec)
