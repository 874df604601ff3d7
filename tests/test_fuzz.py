"""Fuzzing the front end: seeded mutations of every shipped spec, task and catalogue file.

Each case mutates one shipped file (a value replaced by an extreme or wrong-typed one, a key
dropped or misspelt, a YAML tag of the wrong kind, a control or line-separator character
inserted, the text cut short, a line duplicated) and loads it as a user would: a spec through
``emdyn.load`` (the whole model build), a task through ``load_task``. The invariant:

- the result is a SpecError / EmdynError, or a model (a task) that loaded;
- never another exception, never a hang (each case has a time budget), never a crash;
- a mutated spec that loads and whose model has the shipped structure runs a short
  simulation on the shipped compiled library with the mutant's parameters (no compile per
  case), which again ends in success or an EmdynError.

The default run tries 300 cases (~12 s); ``pytest -m fuzz`` 5000 more, other seeds (~3 min);
``EMDYN_FUZZ_CASES`` overrides the default count.
"""

from __future__ import annotations

import contextlib
import os
import random
import re
import shutil
import signal
import warnings
from pathlib import Path

import numpy as np
import pytest

import emdyn
from emdyn.errors import EmdynError
from emdyn.optimization import load_task
from emdyn.optimization.task import is_task_file
from emdyn.spec.loader import shipped_catalog

from conftest import SPECS

CASES = int(os.environ.get("EMDYN_FUZZ_CASES", "300"))
SLOW_CASES = 5000
#: Seconds one case may take (a build of the largest shipped model takes ~3 s).
BUDGET_S = 60
FILES = sorted(SPECS.glob("*.yaml")) + sorted(shipped_catalog().glob("*.yaml"))

#: Values a mutation puts where a scalar was.
REPLACEMENTS = [
    "0", "-1", "1e400", "-1e400", "1e-320", "9" * 400, "nan", ".nan", ".inf", "-.inf", "''", "~", "[]", "{}",
    "[1, 2, 3]", "{a: 1}", "true", "yes", "!!float fifty", "!!float ''", "!!float 0x10", "!!bool maybe",
    "!!timestamp fifty", "!!timestamp 2001-13-45", "!!int 1.5", "!!binary x", "!!python/object:os.system x",
    "1 V/0", "0.468 V/0", "12 parsecs", "3 kg", "1 rad/s^400", "sin(", "1/0", "t^t^t^t^t", "step(t-1e308)",
    "floor(1e9*t)", "\"\\x00\"", "\"\\u2028qd0: 5\"", "&a [*a]", "*undefined", "'" + "x" * 70 + "'",
]
#: Characters a mutation inserts into a line.
INSERTIONS = ["\u2028", "\u2029", "\u0085", "\x00", "\x07", "\t", "\ufeff", "\u202e", ":", "-", "{", "[", "#", "&",
              "*", "!", "%", "@", "`", "|", ">"]


def mutate(text: str, rng: random.Random) -> str:
    """One random mutation of a YAML file's text."""
    lines = text.split("\n")
    body = [i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    i = rng.choice(body)
    line = lines[i]
    kind = rng.randrange(7)
    if kind == 0:  # replace a scalar value
        m = re.match(r"^(\s*(?:- )?[\w.]+:\s*)(\S.*)$", line)
        if m:
            lines[i] = m.group(1) + rng.choice(REPLACEMENTS)
        else:
            lines[i] = re.sub(r"-?\d+(\.\d+)?(e-?\d+)?", lambda _: rng.choice(REPLACEMENTS[:9]), line, count=1)
    elif kind == 1:  # drop the line (a required key, a list entry)
        del lines[i]
    elif kind == 2:  # misspell a key
        lines[i] = re.sub(r"^(\s*(?:- )?)(\w)(\w)", lambda m: m.group(1) + m.group(3) + m.group(2), line, count=1)
    elif kind == 3:  # insert a character
        k = rng.randrange(len(line) + 1)
        lines[i] = line[:k] + rng.choice(INSERTIONS) + line[k:]
    elif kind == 4:  # cut the file short
        return "\n".join(lines[:i]) + "\n" + line[:rng.randrange(len(line) + 1)]
    elif kind == 5:  # duplicate a line (a duplicate key, a repeated joint)
        lines.insert(i, line)
    else:  # a number scaled by an extreme factor, its unit kept
        lines[i] = re.sub(r"(?<![\w.])(\d+(?:\.\d+)?)(?![\w.])",
                          lambda m: repr(float(m.group(1)) * rng.choice([0.0, -1.0, 1e-30, 1e30, 1e300])), line,
                          count=1)
    return "\n".join(lines)


class _Timeout(Exception):
    pass


@contextlib.contextmanager
def _budget(seconds: int):
    def expire(_signum, _frame):
        raise _Timeout(f"the case ran longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A copy of specs/ (tasks name their spec by a relative path)."""
    folder = tmp_path_factory.mktemp("fuzz") / "specs"
    shutil.copytree(SPECS, folder)
    return folder


def _structure(model) -> tuple:
    return model.state_names, model.output_names, model.parameters.names, model.backend


def _case(seed: int, workspace: Path, compiled) -> str:
    rng = random.Random(seed)
    source = FILES[seed % len(FILES)]
    mutant = workspace / f"fuzz_{seed}_{source.name}"
    mutant.write_text(mutate(source.read_text(encoding="utf-8"), rng), encoding="utf-8")
    try:
        with _budget(BUDGET_S):
            if source.parent == shipped_catalog():
                # a catalogue entry, named by a spec beside it (in motors/)
                motors = workspace / f"fuzz_{seed}" / "motors"
                motors.mkdir(parents=True)
                (motors / source.name).write_text(mutant.read_text(encoding="utf-8"), encoding="utf-8")
                spec = motors.parent / "robot3.yaml"
                shutil.copy(SPECS / "robot3.yaml", spec)
                emdyn.load(spec)
                return "loaded"
            if is_task_file(source):
                load_task(mutant)
                return "loaded"
            model = emdyn.load(mutant)
            name = source.stem
            shipped = compiled.get(name)
            if shipped is None or _structure(model) != _structure(shipped.model):
                return "loaded"
            p = dict(zip(model.parameters.names, model.parameters.values))
            shipped.simulate(0.05, dt=0.01, params=p, x0=model.default_x0(), max_steps=20000)
            return "simulated"
    except EmdynError:
        return "refused"
    finally:
        mutant.unlink(missing_ok=True)


@pytest.fixture(scope="module")
def shipped_simulators(compiled):
    return {name: compiled(name) for name in ("robot3", "pendulum", "fourbar", "motor_inertia", "slider_crank")}


def _fuzz(seeds, workspace, simulators) -> None:
    """Each seed's case refused with an emdyn error or loaded (and simulated); and the
    fuzzer reaches all three outcomes (it is not refusing everything, or nothing)."""
    outcomes, failures = {}, []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a mutated start the loops move, a defaulted field: said, not errors
        for seed in seeds:
            try:
                outcome = _case(seed, workspace, simulators)
            except Exception as exc:  # the invariant: nothing but emdyn's own errors
                source = FILES[seed % len(FILES)].name
                failures.append(f"seed {seed} ({source}): {type(exc).__name__}: {str(exc)[:200]}")
                continue
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert not failures, "\n".join(failures)
    assert set(outcomes) == {"refused", "loaded", "simulated"}, outcomes
    np.testing.assert_array_less(0, list(outcomes.values()))


def test_every_mutated_file_is_refused_or_runs(workspace, shipped_simulators):
    _fuzz(range(CASES), workspace, shipped_simulators)


@pytest.mark.fuzz
def test_many_more_mutated_files_are_refused_or_run(workspace, shipped_simulators):
    _fuzz(range(CASES, CASES + SLOW_CASES), workspace, shipped_simulators)
