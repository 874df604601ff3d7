"""The command line refuses bad arguments at parse time, with the argument named, and
turns failures to write into one-line errors (no traceback)."""

from __future__ import annotations

import json

import casadi
import pytest

import emdyn
from emdyn.cli.main import main

from conftest import SPECS

ROBOT3 = str(SPECS / "robot3.yaml")


@pytest.mark.parametrize("args, message", [
    (["--dt", "-0.01"], "argument --dt: must be a finite number > 0, got '-0.01'"),
    (["--dt", "0"], "argument --dt: must be a finite number > 0"),
    (["--t-end", "0"], "argument --t-end: must be a finite number > 0, got '0'"),
    (["--t-end", "nan"], "argument --t-end: must be a finite number > 0, got 'nan'"),
    (["--t-end", "inf"], "argument --t-end: must be a finite number > 0"),
    (["--rtol", "abc"], "argument --rtol: expected a number, got 'abc'"),
    (["--atol=-1e-8"], "argument --atol: must be a finite number > 0"),
    (["--out", "no_such_folder/x.csv"], "argument --out: cannot write 'no_such_folder/x.csv': folder "
                                        "'no_such_folder' does not exist"),
    (["--out", "."], "argument --out: '.' is a folder; give a file name"),
    (["--plot", "fig.foo"], "argument --plot: cannot save a figure as 'fig.foo': the file name must end in one "
                            "of"),
])
def test_simulate_refuses_bad_arguments_before_loading(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", ROBOT3, *args])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err


def test_compile_output_folder_must_be_makeable(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    with pytest.raises(SystemExit) as exit_:
        main(["compile", ROBOT3, "-o", str(afile / "x")])
    assert exit_.value.code == 2
    assert f"cannot make folder '{afile / 'x'}': '{afile}' is not a folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["compile", ROBOT3, "-o", str(afile)])
    assert "exists and is not a folder" in capsys.readouterr().err


def test_a_write_that_fails_late_is_one_line(capsys, tmp_path, monkeypatch):
    """A write that passes the parse-time check but fails later (here: the CSV writer
    raises as on a full disk) is reported as ``emdyn: <file>: <reason>``, status 1."""
    import emdyn.sim.result

    def full_disk(self, path, *a, **k):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(emdyn.sim.result.Result, "to_csv", full_disk)
    out = tmp_path / "r.csv"
    assert main(["simulate", ROBOT3, "--t-end", "0.05", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.strip().endswith(f"emdyn: could not write the result to {out}: No space left on device"), err


def test_out_writes_npz_by_its_suffix_and_refuses_other_suffixes(capsys, tmp_path):
    """``--out r.npz`` used to write CSV text into r.npz."""
    import numpy as np

    out = tmp_path / "r.npz"
    assert main(["simulate", ROBOT3, "--t-end", "0.01", "--out", str(out)]) == 0
    data = np.load(out)
    assert data["t"][-1] == 0.01 and data["x"].shape == (len(data["t"]), 9)
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", ROBOT3, "--out", str(tmp_path / "r.json")])
    assert exit_.value.code == 2
    assert "the file name must end in .csv or .npz" in capsys.readouterr().err


def _failing_pendulum(write_spec) -> str:
    """The pendulum driven by 1/(0.05 - t) V: the integrator fails near t = 0.05 s."""
    text = (SPECS / "pendulum.yaml").read_text()
    start = text.index("    input:")
    end = text.index("\n", start)
    return str(write_spec(text[:start] + '    input: "1/(0.05 - t)"' + text[end:], name="failpend.yaml"))


def test_a_failed_run_is_said_first_and_its_partial_result_written(capsys, tmp_path, write_spec, monkeypatch):
    """The partial result's message gives the last output time written (it gave how far the
    integrator got, 0.05 s, with rows only to 0.04 s); a partial result that cannot be
    written no longer hides the failure."""
    spec = _failing_pendulum(write_spec)
    out = tmp_path / "f.csv"
    assert main(["simulate", spec, "--t-end", "0.1", "--dt", "0.02", "--out", str(out)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("emdyn: simulation of 'pendulum' failed:") and "t = 0.0" in err[0], err
    assert err[1] == f"wrote partial result (t = 0 .. 0.04 s, the last output time reached) to {out}"
    assert out.read_text().splitlines()[-1].startswith("0.04")
    import emdyn.cli.args

    blocked = tmp_path / "f2.csv"
    blocked.mkdir()  # a folder where the file goes: stands in for a write that fails late
    monkeypatch.setattr(emdyn.cli.args, "file_to_write", lambda text: text)  # (the parse-time check)
    assert main(["simulate", spec, "--t-end", "0.1", "--dt", "0.02", "--out", str(blocked)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("emdyn: simulation of 'pendulum' failed:"), err
    assert err[1].startswith(f"emdyn: could not write the partial result (t = 0 .. 0.04 s, the last output time "
                             f"reached) to {blocked}: "), err


def test_ctrl_c_is_one_line_and_status_130(capsys, monkeypatch):
    import emdyn.sim.simulator

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(emdyn.sim.simulator.Simulator, "simulate", interrupted)
    assert main(["simulate", ROBOT3, "--t-end", "0.01"]) == 130
    assert capsys.readouterr().err == "emdyn: interrupted (Ctrl-C); nothing written\n"


@pytest.mark.parametrize("item, message", [
    ("motors.m1.gear=0", "--set motors.m1.gear=0: parameter 'motors.m1.gear' = 0.0: must be non-zero"),
    ("bodies.link2.mass=-3", "parameter 'bodies.link2.mass' = -3.0 kg: must be >= 0"),
    ("motors.m1.La=-1 mH", "parameter 'motors.m1.La' = -0.001 H: must stay > 0"),
    ("motors.m2.driver.gain=0", "parameter 'motors.m2.driver.gain' = 0.0: must be > 0"),
    ("=5", "--set expects NAME=VALUE, got '=5'"),
    ("m1.gearr=3", "unknown parameter 'm1.gearr'; did you mean 'motors.m1.gear', "),
    ("link1.inertia.xx=-1", "--set: parameters of 'bodies.link1' after the overrides: inertia must be positive "
                            "semidefinite"),
])
def test_set_applies_the_spec_checks(item, message, capsys):
    assert main(["simulate", ROBOT3, "--t-end", "0.01", "--set", item]) == 2  # a usage error, as argparse's
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_verbose_logs_the_cache_decision(capsys):
    import logging

    logger = logging.getLogger("emdyn")
    handlers, level = list(logger.handlers), logger.level
    try:
        assert main(["-v", "compile", ROBOT3]) == 0
        err = capsys.readouterr().err
        assert "emdyn.codegen: cache hit for emdyn_robot3" in err or "emdyn.codegen: compiled emdyn_robot3" in err, err
    finally:
        logger.handlers[:] = handlers
        logger.setLevel(level)


@pytest.mark.parametrize("command, message", [
    (["simulate"], "has no states (every joint is fixed or locked, and no motor adds a current): nothing to compile"),
    (["modes"], "has no states"),
    (["animate", "--out", "{tmp}/a.gif"], "has no states"),
    (["compare", "--out", "{tmp}/c"], "has no motors: no motor and ideal-torque runs to compare"),
])
def test_a_model_without_states_or_motors_is_one_line(command, message, capsys, tmp_path, write_spec):
    """Every joint locked: a ufunc TypeError (modes), a C 'n = 0' ValueError (compare,
    animate) or a ZeroDivisionError after the files (compare without motors) before."""
    spec = write_spec("""
        format: emdyn/1
        bodies: {b: {mass: 1 kg, inertia: {xx: 1, yy: 1, zz: 1}}}
        joints: {j: {type: revolute, parent: world, child: b, axis: [0, 0, 1], locked: true}}
        """)
    args = [a.replace("{tmp}", str(tmp_path)) for a in command]
    assert main([args[0], str(spec), *args[1:]]) == 1
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()


def test_modes_at_a_start_that_is_no_equilibrium_says_so(capsys):
    """The pendulum starts at 5 deg: its modes there are not those of a rest point."""
    assert main(["modes", str(SPECS / "pendulum.yaml"), "--n", "1"]) == 0
    out = capsys.readouterr().out
    assert "note: the start is not an equilibrium (der(pivot.qd) = -1.633 rad/s^2)" in out
    assert main(["modes", str(SPECS / "pendulum.yaml"), "--n", "1", "--at", "equilibrium"]) == 0
    assert "not an equilibrium" not in capsys.readouterr().out


@pytest.mark.parametrize("text, message", [
    ("t,j1.q,j2.q,j3.q\n", "has a header but no rows"),
    ("t,j1.q,j2.q,j3.q\n0,0,0,x\n", "not a table of numbers under its header"),
])
def test_animate_a_broken_result_csv_is_one_line(text, message, capsys, tmp_path):
    csv = tmp_path / "r.csv"
    csv.write_text(text)
    assert main(["animate", ROBOT3, "--result", str(csv), "--out", str(tmp_path / "a.gif")]) == 1
    err = capsys.readouterr().err
    assert message in err and str(csv) in err and len(err.strip().splitlines()) == 1, err


def test_compare_checks_its_default_folder_before_the_runs(capsys, tmp_path, monkeypatch):
    """compare-<name> taken by a file: said at once (it was "File exists" after both runs)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "compare-pendulum").write_text("a file")
    import emdyn.studies.comparison

    monkeypatch.setattr(emdyn.studies.comparison, "compare", lambda *a, **k: pytest.fail("ran before the folder check"))
    assert main(["compare", str(SPECS / "pendulum.yaml"), "--t-end", "0.1"]) == 2
    assert "the default output folder: 'compare-pendulum' exists and is not a folder" in capsys.readouterr().err


def test_a_warning_on_the_command_line_is_one_emdyn_line(capsys, write_spec):
    """Not Python's "<script>:8: UserWarning: ..." with a line of the emdyn script."""
    text = (SPECS / "fourbar.yaml").read_text().replace("    q0: -60 deg\n", "    q0: -60 deg\n    qd0: 5\n", 1)
    assert main(["check", str(write_spec(text))]) == 0
    err = capsys.readouterr().err
    assert err.startswith("emdyn: warning: 'fourbar': closing the loop(s) ['j4'] moved the spec's start: joint 'j2'")
    assert "UserWarning" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("command, dt", [("simulate", "1e-12"), ("simulate", "1e-320"), ("compare", "1e-12")])
def test_a_dt_that_makes_too_many_output_times_is_one_line(command, dt, capsys, tmp_path):
    """It was a 7 TiB allocation error (1e-12) or an OverflowError (1e-320)."""
    out = ["--out", str(tmp_path / "cmp")] if command == "compare" else []
    assert main([command, ROBOT3, "--t-end", "1", "--dt", dt, *out]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"emdyn: `dt` = {float(dt)!r} s over `t_end` = 1.0 s would give ") and \
        err.rstrip().endswith("output intervals; at most 1e+07: give a larger dt"), err


def test_animate_reads_the_npz_that_simulate_writes(tmp_path, capsys):
    result = tmp_path / "r.npz"
    assert main(["simulate", ROBOT3, "--t-end", "0.05", "--dt", "0.01", "--out", str(result)]) == 0
    assert main(["animate", ROBOT3, "--result", str(result), "--frames", "3", "--out", str(tmp_path / "a.gif")]) == 0
    assert (tmp_path / "a.gif").stat().st_size > 0


def test_compile_writes_the_c_without_a_compiler_and_warns_of_stale_files(tmp_path, capsys, monkeypatch):
    """The C is wanted to build elsewhere: it was not written when no compiler was found.
    A file an earlier emdyn emitted for this model is named (`cc DIR/*.c` would link it:
    multiple definitions)."""
    out = tmp_path / "c"
    out.mkdir()
    (out / "pendulum_functions.c").write_text("/* an earlier layout */\n")
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    assert main(["compile", str(SPECS / "pendulum.yaml"), "-o", str(out), "--rebuild", "always"]) == 1
    captured = capsys.readouterr()
    assert sorted(p.name for p in out.glob("pendulum_*.c")) == [
        "pendulum_functions.c", "pendulum_model.c", "pendulum_newton.c", "pendulum_outputs.c", "pendulum_residual.c"]
    assert "wrote 8 changed file(s) of 8 (the C and generator.json)" in captured.out
    record = json.loads((out / "generator.json").read_text())
    assert record == {"casadi": casadi.__version__, "emdyn": emdyn.__version__}
    assert "its model descriptor is emdyn_pendulum_model (-DEMDYN_MODEL=emdyn_pendulum_model" in captured.out
    assert f"{out} also holds pendulum_functions.c, which this model no longer emits" in captured.err
    assert "C compiler" in captured.err and "not found" in captured.err
    ideal = tmp_path / "ideal"  # its own files and symbols: it links beside the motor build
    assert main(["compile", str(SPECS / "pendulum.yaml"), "--mode", "ideal", "-o", str(ideal)]) == 1
    assert "emdyn_pendulum_ideal_model" in capsys.readouterr().out
    assert sorted(p.name for p in ideal.glob("*.c"))[0] == "pendulum_ideal_model.c"
