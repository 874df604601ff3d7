"""The package's shape: stages that import only downward, no cycles, no import of the
root package from inside it, a README Layout that names the stages that exist, and an
``import emdyn`` that loads neither CasADi nor matplotlib.

The import contracts are import-linter's (``[tool.importlinter]`` in pyproject.toml); its
import graph holds every import statement, function-local ones included.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

PACKAGE = ROOT / "emdyn"
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"


def _lint_imports(cwd: Path, env_path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT_IMPORTS), str(cwd / "pyproject.toml"), "--no-cache"], cwd=cwd,
                          capture_output=True, text=True, timeout=300,
                          env={"PYTHONPATH": str(env_path), "PATH": "/usr/bin:/bin"})


def test_the_import_contracts_hold():
    out = _lint_imports(ROOT, ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Contracts: 2 kept, 0 broken." in out.stdout, out.stdout


LAYERS, CYCLES = "Stages import only from the stages below them", "No import cycle among the modules of a stage"


@pytest.mark.parametrize("module, line, broken, kept", [
    # a model method that compiles: the upward import Model.compile would need
    ("model/model.py", "def _probe():\n    from emdyn.sim import compile\n", LAYERS, CYCLES),
    # two modules of one stage importing each other (inside a function too)
    ("spec/units.py", "def _probe():\n    from emdyn.spec import loader\n", CYCLES, LAYERS),
])
def test_the_contracts_catch_an_upward_import_and_a_cycle(tmp_path, module, line, broken, kept):
    """The contracts are not vacuous: a copy of the package with one forbidden import,
    inside a function, breaks the contract it should."""
    shutil.copytree(PACKAGE, tmp_path / "emdyn", ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.o"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    with open(tmp_path / "emdyn" / module, "a", encoding="utf-8") as fh:
        fh.write("\n\n" + line)
    out = _lint_imports(tmp_path, tmp_path)
    assert out.returncode != 0, out.stdout
    assert f"{broken} BROKEN" in out.stdout and f"{kept} KEPT" in out.stdout, out.stdout


def _imports_of_the_root(path: Path) -> list[str]:
    """``import emdyn`` / ``from emdyn import name`` (name not a subpackage) in ``path``."""
    stages = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    stages |= {p.stem for p in PACKAGE.glob("*.py")}
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [f"line {node.lineno}: import {a.name}" for a in node.names if a.name == "emdyn"]
        elif isinstance(node, ast.ImportFrom) and node.module == "emdyn" and node.level == 0:
            found += [f"line {node.lineno}: from emdyn import {a.name}" for a in node.names if a.name not in stages]
    return found


def test_no_module_of_the_package_imports_the_package_root():
    """The root ``emdyn`` re-exports the stages; a stage that imported it would import every
    stage above it (library code calling emdyn.load was such a cycle)."""
    offenders = {str(p.relative_to(ROOT)): hits for p in sorted(PACKAGE.rglob("*.py"))
                 if p.parent != PACKAGE and (hits := _imports_of_the_root(p))}
    assert not offenders, offenders


def test_the_folder_listing_is_the_stages_of_the_readme_layout():
    """README's Layout section names every stage package, in the order of the data flow,
    and no other; emdyn/ holds at most the root, errors and the version as flat modules."""
    section = ROOT.joinpath("README.md").read_text(encoding="utf-8").split("## Layout", 1)[1].split("\n## ", 1)[0]
    named = list(dict.fromkeys(re.findall(r"`emdyn/(\w+)/`", section)))
    packages = sorted(p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file())
    assert sorted(named) == packages, (named, packages)
    import tomllib

    layers = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"][0]["layers"]
    order = [name.strip() for layer in reversed(layers) for name in layer.split("|")]
    stage_order = [n for n in order if n in named]
    assert named == stage_order, "README's Layout lists the stages out of their import order"
    assert sorted(p.name for p in PACKAGE.glob("*.py")) == ["__init__.py", "__main__.py", "_version.py", "errors.py",
                                                           "files.py"]


def test_ruff_finds_nothing():
    """The linter configured in pyproject.toml ([tool.ruff]) is clean on the package, the
    tests, the benchmarks and the docs scripts."""
    out = subprocess.run([str(Path(sys.executable).parent / "ruff"), "check", "--no-cache", "."], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr


def test_import_emdyn_loads_neither_casadi_nor_matplotlib():
    """``import emdyn`` and the command line's option tables cost no CasADi or matplotlib
    import; importing the figures module leaves matplotlib's backend choice alone."""
    code = ("import sys, emdyn, emdyn.viz.options, emdyn.cli.args\n"
            "print(sorted(m for m in ('casadi', 'matplotlib') if m in sys.modules))\n"
            "import matplotlib\n"
            "before = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
            "import emdyn.viz.results\n"
            "print(before == dict.__getitem__(matplotlib.rcParams, 'backend'))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120,
                         env={"PATH": "/usr/bin:/bin"}).stdout.split("\n")
    assert out[0] == "[]" and out[1] == "True", out
