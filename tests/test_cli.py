"""The command line refuses bad arguments at parse time, with the argument named, and
turns failures to write into one-line errors (no traceback)."""

from __future__ import annotations

import pytest

from conftest import SPECS
from emdyn.cli import main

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
    import emdyn.result

    def full_disk(self, path, *a, **k):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(emdyn.result.Result, "to_csv", full_disk)
    out = tmp_path / "r.csv"
    assert main(["simulate", ROBOT3, "--t-end", "0.05", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.strip().endswith(f"emdyn: {out}: No space left on device"), err


@pytest.mark.parametrize("item, message", [
    ("motors.m1.gear=0", "--set motors.m1.gear=0: parameter 'motors.m1.gear' = 0.0: must be non-zero"),
    ("bodies.link2.mass=-3", "parameter 'bodies.link2.mass' = -3.0 kg: must be >= 0"),
    ("motors.m1.La=-1 mH", "parameter 'motors.m1.La' = -0.001 H: must stay > 0"),
    ("motors.m2.driver.gain=0", "parameter 'motors.m2.driver.gain' = 0.0: must be > 0"),
    ("=5", "--set expects NAME=VALUE, got '=5'"),
    ("m1.gearr=3", "unknown parameter 'm1.gearr'; did you mean 'motors.m1.gear', "),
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
    import emdyn.compare

    monkeypatch.setattr(emdyn.compare, "compare", lambda *a, **k: pytest.fail("ran before the folder check"))
    assert main(["compare", str(SPECS / "pendulum.yaml"), "--t-end", "0.1"]) == 2
    assert "the default output folder: 'compare-pendulum' exists and is not a folder" in capsys.readouterr().err


def test_a_warning_on_the_command_line_is_one_emdyn_line(capsys, write_spec):
    """Not Python's "<script>:8: UserWarning: ..." with a line of the emdyn script."""
    text = (SPECS / "fourbar.yaml").read_text().replace("    q0: -60 deg\n", "    q0: -60 deg\n    qd0: 5\n", 1)
    assert main(["check", str(write_spec(text))]) == 0
    err = capsys.readouterr().err
    assert err.startswith("emdyn: warning: 'fourbar': closing the loop(s) ['j4'] moved the spec's start: joint 'j2'")
    assert "UserWarning" not in err and len(err.strip().splitlines()) == 1
