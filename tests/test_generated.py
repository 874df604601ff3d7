"""generated/<spec>/ holds the C of every shipped spec, byte-identical to what emdyn emits
now; codegen is deterministic; names never reach C unescaped."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

import emdyn
from conftest import ROOT, SPECS
from emdyn.codegen.c_text import c_identifier, c_string
from emdyn.codegen.emit import generate

# Model specs only: optimization task files (`format: emdyn-task/1`, e.g.
# specs/robot3_rest_to_rest.yaml) name a spec and have no generated C of their own.
SHIPPED = sorted(p.stem for p in SPECS.glob("*.yaml")
                 if "format: emdyn-task/1" not in (line.strip() for line in p.read_text(encoding="utf-8").splitlines()))
REGENERATE = "regenerate with: emdyn compile specs/{0}.yaml -o generated/{0}"


@pytest.mark.parametrize("name", SHIPPED)
def test_generated_c_is_up_to_date(name):
    gen = generate(emdyn.load(SPECS / f"{name}.yaml"))
    folder = ROOT / "generated" / name
    assert folder.is_dir(), f"generated/{name}/ is missing; " + REGENERATE.format(name)
    on_disk = {p.name: p.read_text() for p in folder.iterdir() if p.is_file()}
    assert set(on_disk) == set(gen.files), REGENERATE.format(name)
    stale = [f for f, text in gen.files.items() if on_disk[f] != text]
    assert not stale, f"stale: {stale}; " + REGENERATE.format(name)


def test_codegen_is_deterministic():
    a = generate(emdyn.load(SPECS / "robot3.yaml"))
    b = generate(emdyn.load(SPECS / "robot3.yaml"))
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


def test_standalone_c_matches_the_python_path(tmp_path, compiled):
    """The documented cc command builds generated/robot3 + the runtime + main.c into a
    Python-free simulator whose CSV equals the Python path's."""
    runtime = ROOT / "emdyn" / "runtime"
    exe = tmp_path / "robot3"
    cmd = ["cc", "-O2", "-std=c99", f"-I{runtime}", "-DEMDYN_MODEL=emdyn_robot3_model",
           *sorted(str(p) for p in (ROOT / "generated" / "robot3").glob("*.c")),
           *(str(runtime / f) for f in ("bdf.c", "signals.c", "simulate.c", "rbd.c", "main.c")), "-lm", "-o", str(exe)]
    subprocess.run(cmd, check=True, capture_output=True)
    out = subprocess.run([str(exe), "3", "0.01", "1e-6", "1e-8"], check=True, capture_output=True, text=True)
    lines = out.stdout.splitlines()
    res = compiled("robot3").simulate(3.0, dt=0.01, rtol=1e-6, atol=1e-8)
    assert lines[0].split(",") == ["t", *res.output_names]
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert data.shape == (len(res.t), 1 + len(res.output_names))
    np.testing.assert_allclose(data[:, 0], res.t, rtol=0, atol=1e-15)
    np.testing.assert_allclose(data[:, 1:], res.y, rtol=1e-9, atol=1e-12)
