"""Shared fixtures: paths of shipped specs, and a writer for throw-away specs."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"


@pytest.fixture
def write_spec(tmp_path):
    """Write YAML text (dedented) to a file and return its path."""

    def write(text: str, name: str = "spec.yaml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
        return path

    return write


@pytest.fixture(scope="session", autouse=True)
def _emdyn_cache(tmp_path_factory):
    """A fresh library cache for the whole test run: every model is really compiled
    once, and the user's own cache is left alone."""
    import os

    path = tmp_path_factory.mktemp("emdyn-cache")
    old = os.environ.get("EMDYN_CACHE")
    os.environ["EMDYN_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("EMDYN_CACHE", None)
    else:
        os.environ["EMDYN_CACHE"] = old


@pytest.fixture(scope="session")
def compiled():
    """``compiled("robot3", mode="motor")``: the Simulator of a shipped spec, compiled
    once per test session."""
    import emdyn

    sims = {}

    def get(name: str, mode: str = "motor"):
        key = (name, mode)
        if key not in sims:
            sims[key] = emdyn.compile(emdyn.load(SPECS / f"{name}.yaml", mode=mode))
        return sims[key]

    return get
