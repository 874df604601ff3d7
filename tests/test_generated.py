"""generated/<spec>/ holds the C of every shipped spec, byte-identical to what emdyn emits
now; codegen is deterministic; names never reach C unescaped."""

from __future__ import annotations

import json
import subprocess

import casadi as ca
import numpy as np
import pytest

import emdyn
from emdyn.codegen.c_text import c_identifier, c_string
from emdyn.codegen.emit import GENERATOR_RECORD, generate

from conftest import ROOT, SPECS

# Model specs only: optimization task files (`format: emdyn-task/1`, e.g.
# specs/robot3_rest_to_rest.yaml) name a spec and have no generated C of their own.
SHIPPED = sorted(p.stem for p in SPECS.glob("*.yaml")
                 if "format: emdyn-task/1" not in (line.strip() for line in p.read_text(encoding="utf-8").splitlines()))
REGENERATE = "regenerate with: emdyn compile specs/{0}.yaml -o generated/{0}"


@pytest.mark.parametrize("name", SHIPPED)
def test_generated_c_is_up_to_date(name):
    """Byte for byte, where the CasADi that wrote generated/<name> is installed (its
    generator.json says which); elsewhere CasADi's own text may differ, and the test says
    it skipped."""
    folder = ROOT / "generated" / name
    assert folder.is_dir(), f"generated/{name}/ is missing; " + REGENERATE.format(name)
    record = json.loads((folder / GENERATOR_RECORD).read_text())
    if record["casadi"] != ca.__version__:
        pytest.skip(f"generated/{name} was written by CasADi {record['casadi']}, this is CasADi {ca.__version__}: "
                    "its bytes are not compared (the C is checked by compiling and running it elsewhere)")
    gen = generate(emdyn.load(SPECS / f"{name}.yaml").dae)
    on_disk = {p.name: p.read_text() for p in folder.iterdir() if p.is_file() and p.name != GENERATOR_RECORD}
    assert set(on_disk) == set(gen.files), REGENERATE.format(name)
    stale = [f for f, text in gen.files.items() if on_disk[f] != text]
    assert not stale, f"stale: {stale}; " + REGENERATE.format(name)


def test_codegen_is_deterministic():
    a = generate(emdyn.load(SPECS / "robot3.yaml").dae)
    b = generate(emdyn.load(SPECS / "robot3.yaml").dae)
    assert a.files == b.files


def test_c_strings_cannot_inject():
    nasty = 'x"; system("rm -rf /"); /* \\ ??= */ \n'
    lit = c_string(nasty)
    assert lit.startswith('"') and lit.endswith('"')
    inner = lit[1:-1]
    assert '"' not in inner and "\n" not in inner and "??" not in inner
    # the C compiler reads back exactly the original bytes
    assert c_identifier("m1.i; drop") == "m1_i__drop" and c_identifier("9x") == "_9x"


def test_c_string_roundtrip_through_the_compiler(tmp_path):
    nasty = 'a"b\\c??=d*/e\n\tf\u00e9'
    src = tmp_path / "s.c"
    src.write_text(f'#include <stdio.h>\nint main(void) {{ fputs({c_string(nasty)}, stdout); return 0; }}\n')
    exe = tmp_path / "s"
    subprocess.run(["cc", "-std=c99", "-o", str(exe), str(src)], check=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True).stdout
    assert out == nasty.encode("utf-8")


@pytest.mark.parametrize("name, runs", [
    ("robot3", [("3", "0.01"), ("3", "0.7")]),  # 0.7 s does not divide 3 s: a short last interval
    ("fourbar", [("1", "0.01")]),  # closed loop: the constraint tolerance of simulate()
])
def test_standalone_c_matches_the_python_path(tmp_path, compiled, name, runs):
    """The documented cc command builds generated/<spec> + the runtime + main.c into a
    Python-free simulator whose CSV (times and outputs) equals the Python path's."""
    runtime = ROOT / "emdyn" / "runtime"
    exe = tmp_path / name
    cmd = ["cc", "-O2", "-std=c99", f"-I{runtime}", f"-DEMDYN_MODEL=emdyn_{name}_model",
           *sorted(str(p) for p in (ROOT / "generated" / name).glob("*.c")),
           *sorted(str(p) for p in runtime.glob("*.c")), str(runtime / "programs" / "main.c"), "-lm", "-o", str(exe)]
    subprocess.run(cmd, check=True, capture_output=True)
    sim = compiled(name)
    for t_end, dt in runs:
        out = subprocess.run([str(exe), t_end, dt, "1e-6", "1e-8"], check=True, capture_output=True, text=True)
        lines = out.stdout.splitlines()
        res = sim.simulate(float(t_end), dt=float(dt), rtol=1e-6, atol=1e-8)
        assert res.t[-1] == float(t_end)
        assert lines[0].split(",") == ["t", *res.output_names]
        data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
        assert data.shape == (len(res.t), 1 + len(res.output_names)), (name, dt)
        np.testing.assert_array_equal(data[:, 0], res.t)
        np.testing.assert_allclose(data[:, 1:], res.y, rtol=1e-9, atol=1e-12)


def test_runtime_builds_without_posix_and_gives_the_same_csv(tmp_path):
    """-DEMDYN_NO_POSIX, for embedded C libraries without clock_gettime and sigaction: the
    runtime builds as strict C99 (-pedantic -Werror: any POSIX call would be an implicit
    declaration) and the standalone simulator writes the same CSV as the POSIX build (the
    flag did not compile before: the SIGINT code used sigaction unconditionally)."""
    runtime = ROOT / "emdyn" / "runtime"
    own = [*sorted(str(p) for p in runtime.glob("*.c")), str(runtime / "programs" / "main.c")]
    sources = [*sorted(str(p) for p in (ROOT / "generated" / "motor_inertia").glob("*.c")), *own]
    strict = ["cc", "-std=c99", "-DEMDYN_NO_POSIX", "-pedantic", "-Wall", "-Wextra", "-Werror", "-fsyntax-only",
              f"-I{runtime}", "-DEMDYN_MODEL=emdyn_motor_inertia_model"]
    subprocess.run([*strict, *own], check=True, capture_output=True)  # (CasADi's own C has unused parameters)
    csv = {}
    for variant, flags in (("posix", []), ("no_posix", ["-DEMDYN_NO_POSIX"])):
        exe = tmp_path / variant
        subprocess.run(["cc", "-O1", "-std=c99", *flags, f"-I{runtime}", "-DEMDYN_MODEL=emdyn_motor_inertia_model",
                        *sources, "-lm", "-o", str(exe)], check=True, capture_output=True)
        csv[variant] = subprocess.run([str(exe), "0.05", "0.01"], check=True, capture_output=True,
                                      text=True).stdout
    assert len(csv["posix"].splitlines()) == 7 and csv["no_posix"] == csv["posix"]


def test_motor_and_ideal_builds_of_one_spec_link_into_one_program(tmp_path):
    """The ideal-torque build of a spec carries its own symbols (emdyn_pendulum_ideal_...):
    both modes of one spec link into one program and simulate side by side (they had the
    same symbols: 53 multiple definitions, from the review)."""
    from emdyn.codegen.emit import write

    runtime = ROOT / "emdyn" / "runtime"
    model = emdyn.load(SPECS / "pendulum.yaml")
    folders = []
    for mode in ("motor", "ideal"):
        folder = tmp_path / mode
        write(generate(model.with_mode(mode).dae), folder)
        folders.append(folder)
    main = tmp_path / "both.c"
    main.write_text("""#include <stdio.h>
#include "simulate.h"
extern const emdyn_model emdyn_pendulum_model, emdyn_pendulum_ideal_model;
int main(void)
{
    const emdyn_model *models[2] = {&emdyn_pendulum_model, &emdyn_pendulum_ideal_model};
    int k, i, n_done;
    for (k = 0; k < 2; ++k) {
        const emdyn_model *m = models[k];
        double x[16], xd[16], atol[16], t_out = 0.5, x_out[16];
        bdf_options opt;
        bdf_stats st;
        char msg[256];
        for (i = 0; i < m->nx; ++i) { x[i] = m->x0[i]; xd[i] = m->xd0[i]; atol[i] = 1e-8; }
        bdf_default_options(&opt);
        opt.atol = atol;
        if (emdyn_simulate(m, NULL, NULL, &opt, 0.0, x, xd, 1, &t_out, x_out, NULL, NULL, &n_done, &st, msg, 256))
            return 1;
        printf("%d %.17g\\n", m->nx, x_out[0]);
    }
    return 0;
}
""")
    exe = tmp_path / "both"
    subprocess.run(["cc", "-O1", "-std=c99", f"-I{runtime}", *(str(p) for f in folders for p in sorted(f.glob("*.c"))),
                    *sorted(str(p) for p in runtime.glob("*.c")), str(main), "-lm",
                    "-o", str(exe)], check=True, capture_output=True)
    lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split("\n")
    (nx_motor, q_motor), (nx_ideal, q_ideal) = [line.split() for line in lines[:2]]
    assert (int(nx_motor), int(nx_ideal)) == (3, 2)  # the ideal model has no current
    for mode, q in (("motor", q_motor), ("ideal", q_ideal)):
        res = emdyn.compile(emdyn.load(SPECS / "pendulum.yaml", mode=mode)).simulate(0.5, t_eval=[0.5])
        assert float(q) == pytest.approx(res.x[-1, 0], rel=1e-6, abs=1e-9)


def test_standalone_c_refuses_arguments_it_cannot_run(tmp_path):
    """t_end / dt beyond an int was undefined behaviour (UBSan: 1e300 into int at main.c),
    dt = inf made t_out[0] NaN, a default dt that underflowed was reported as 0 given."""
    runtime = ROOT / "emdyn" / "runtime"
    exe = tmp_path / "motor_inertia"
    subprocess.run(["cc", "-O1", "-std=c99", f"-I{runtime}", "-DEMDYN_MODEL=emdyn_motor_inertia_model",
                    *sorted(str(p) for p in (ROOT / "generated" / "motor_inertia").glob("*.c")),
                    *sorted(str(p) for p in runtime.glob("*.c")), str(runtime / "programs" / "main.c"), "-lm",
                    "-o", str(exe)], check=True, capture_output=True)
    for args, message in [(["1", "1e-300"], "t_end / dt = 1e+300 output intervals; at most 10000000"),
                          (["2147483647", "1"], "at most 10000000 (give a larger dt)"),
                          (["inf"], "argument 1 ('inf') is not a finite number > 0; usage: "),
                          (["1", "inf"], "argument 2 ('inf') is not a finite number > 0"),
                          (["1", "0.5", "inf"], "argument 3 ('inf') is not a finite number > 0"),
                          (["1", "0.5", "1e-6", "0"], "argument 4 ('0') is not a finite number > 0"),
                          (["5e-324"], "dt = t_end / 1000 = 0 is no step; give dt"),
                          (["1", "x"], "argument 2 ('x') is not a finite number > 0"),
                          (["1", "0.5", "3"], "argument 3 ('3') is rtol, which must be < 1"),
                          (["1", "0.5", "1e-6", "1e-8", "9"], "5 arguments, at most 4; usage: ")]:
        run = subprocess.run([str(exe), *args], capture_output=True, text=True)
        assert run.returncode == 2 and message in run.stderr, (args, run.returncode, run.stderr)
        assert run.stdout == ""
    assert subprocess.run([str(exe), "0.01", "0.005"], capture_output=True).returncode == 0
