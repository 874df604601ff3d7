"""emdyn as users install it: a wheel built from the checkout, installed into a fresh
virtual environment outside it, runs a spec of the user's own folder that takes its
motor from the shipped catalogue (``catalog: be343j``) and compiles the shipped C runtime.

The fresh environment gets emdyn from the wheel alone (``pip install --no-deps``); its
dependencies (CasADi, numpy, ...) come from this test environment's site-packages through
a path file, so that the test needs no network and stays fast. The checkout is on no path
of the installed program.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT, SPECS

#: What a user's run needs from the wheel: the catalogue, the runtime's C, the programs.
PACKAGE_DATA = ("emdyn/spec/catalog/be343j.yaml", "emdyn/runtime/bdf.c", "emdyn/runtime/bdf.h",
                "emdyn/runtime/emdyn_model.h")


def _has(package: str, major: int) -> bool:
    if importlib.util.find_spec(package) is None:
        return False
    from importlib.metadata import version

    return int(version(package).split(".")[0]) >= major


def _source_copy(target: Path) -> Path:
    """The checkout's files without what builds leave (setuptools reuses a build/ folder,
    and a file moved since the last build would ship from it)."""
    ignore = shutil.ignore_patterns("build", "*.egg-info", "__pycache__", ".venv", ".git", "*.so", "*.o")
    shutil.copytree(ROOT, target, ignore=ignore)
    return target


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    source = _source_copy(tmp_path_factory.mktemp("source") / "emdyn")
    # with the build backend at hand, this environment builds it (no download); else pip's
    # isolated build fetches it
    isolation = ["--no-build-isolation"] if _has("setuptools", 68) and _has("wheel", 0) else []
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", *isolation, "-w", str(out), str(source)],
                   check=True, capture_output=True, text=True, timeout=600)
    (path,) = out.glob("emdyn-*.whl")
    return path


def test_the_wheel_holds_the_package_data_and_no_tests(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [n for n in PACKAGE_DATA if n not in names]
    assert not missing, missing
    for program in ("main.c", "hil_main.c"):  # the standalone simulators beside the runtime
        assert any(n.startswith("emdyn/runtime/") and n.endswith(f"/{program}") for n in names), program
    assert not any(n.startswith(("tests/", "specs/", "generated/", "benchmarks/")) for n in names)


def test_an_installed_wheel_runs_a_catalogue_spec_from_a_users_folder(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True, timeout=300)
    python = venv / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", str(wheel)], check=True,
                   capture_output=True, text=True, timeout=300)
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # the dependencies of this environment, after the venv's own site-packages (so the
    # wheel's emdyn, not this checkout's editable one, is the one imported)
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    Path(site, "test_dependencies.pth").write_text("\n".join(sorted(deps)) + "\n")

    user = tmp_path / "my project"
    user.mkdir()
    shutil.copy(SPECS / "robot3.yaml", user / "my_robot.yaml")
    assert "catalog: be343j" in (user / "my_robot.yaml").read_text()
    env = {"PATH": f"{venv / 'bin'}{os.pathsep}/usr/bin:/bin", "HOME": str(tmp_path),
           "EMDYN_CACHE": str(tmp_path / "cache")}
    where = subprocess.run([str(python), "-c", "import emdyn, sys; print(emdyn.__file__); print(*sys.path, sep='\\n')"],
                           cwd=user, env=env, check=True, capture_output=True, text=True).stdout.splitlines()
    assert where[0].startswith(site), where
    # the checkout itself must not be importable (its dependencies' venv may live inside it,
    # as CI's .venv does, so only the checkout's own folder is checked, not every path under it)
    assert str(ROOT) not in {str(Path(p).resolve()) for p in where[1:] if p}, where
    run = subprocess.run([str(venv / "bin" / "emdyn"), "simulate", "my_robot.yaml", "--t-end", "0.2",
                          "--out", "robot.csv"], cwd=user, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.startswith("robot3 (motor): t = 0 .. 0.2 s"), run.stdout
    header = (user / "robot.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "j1.q"] and "m2.i" in header


def test_the_main_job_imports_nothing_of_the_test_extras(tmp_path):
    """The README's first command installs emdyn without the test extras: what `emdyn
    simulate --plot` imports must come from the core dependencies (scipy, imported through
    emdyn.analysis once simulate reported limit violations, was a test extra then)."""
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["test"]
    import_names = {"pin": "pinocchio", "import-linter": "importlinter", "example-robot-data": "example_robot_data"}
    forbidden = {import_names.get(n, n).replace("-", "_") for n in (re.split(r"[<>=\[ ]", e)[0] for e in extras)}
    assert {"pinocchio", "pytest", "hypothesis"} <= forbidden
    code = ("import sys; from emdyn.cli.main import main; "
            f"main(['simulate', {str(SPECS / 'robot3.yaml')!r}, '--t-end', '0.1', '--plot', "
            f"{str(tmp_path / 'r.png')!r}]); print(sorted({{m.split('.')[0] for m in sys.modules}}))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    imported = set(ast.literal_eval(run.stdout.strip().splitlines()[-1]))
    assert not imported & forbidden, imported & forbidden
