"""Tests of the C compiler driver and its content-addressed library cache."""

from __future__ import annotations

import ctypes
import json
import logging
import multiprocessing
import re
import shutil
import stat
import subprocess
import threading
import time
from pathlib import Path

import pytest

from emdyn.codegen import cache, compiler
from emdyn.codegen.compiler import (
    DEFAULT_FLAGS,
    BuildResult,
    build_shared_library,
    compiler_identity,
    resolve_compiler,
)
from emdyn.errors import CompileError

REAL_CC = shutil.which("cc")
pytestmark = pytest.mark.skipif(REAL_CC is None, reason="no C compiler 'cc' on PATH")

#: Header + source pair: the header must be found beside the .c file, and
#: sqrt checks that -lm is linked.
TINY_SOURCES = {
    "tiny.h": "double tiny_hypot(double a, double b);\n",
    "tiny.c": (
        '#include <math.h>\n#include "tiny.h"\n'
        "double tiny_hypot(double a, double b) { return sqrt(a * a + b * b); }\n"
    ),
}

#: Seconds the concurrency wrapper sleeps before a real compile, so that all
#: builders are inside build_shared_library at the same time.
CONCURRENT_COMPILE_DELAY_S = 0.5
N_CONCURRENT = 3


def _call_hypot(path: Path, a: float = 3.0, b: float = 4.0) -> float:
    lib = ctypes.CDLL(str(path))
    lib.tiny_hypot.restype = ctypes.c_double
    lib.tiny_hypot.argtypes = [ctypes.c_double, ctypes.c_double]
    return lib.tiny_hypot(a, b)


def _write_script(path: Path, body: str) -> Path:
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return path


@pytest.fixture
def counting_cc(tmp_path):
    """A compiler wrapper that logs every invocation; returns (script, log)."""
    log = tmp_path / "cc-invocations.log"
    log.write_text("")
    script = _write_script(tmp_path / "counting-cc",
                           f'echo "$*" >> "{log}"\nexec "{REAL_CC}" "$@"\n')
    return str(script), log


def _compile_lines(log: Path) -> list[str]:
    """Invocations that compile (not identity probes)."""
    return [line for line in log.read_text().splitlines() if " -o " in f" {line} "]


def _temp_dirs(root: Path) -> list[Path]:
    return [p for p in root.iterdir() if p.name.startswith(cache.TEMP_PREFIX)]


def test_compile_and_call(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="emdyn.codegen")
    res = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path / "c")
    assert isinstance(res, BuildResult)
    assert not res.cache_hit and res.compile_seconds > 0
    assert res.path == tmp_path / "c" / f"tiny-{res.key[:16]}" / "libtiny.so"
    assert _call_hypot(res.path) == pytest.approx(5.0)
    assert len(res.key) == 64
    assert res.command[-1] == "-lm"
    for flag in ("-shared", "-fPIC", "-std=c99"):
        assert flag in res.command
    manifest = json.loads((res.path.parent / "manifest.json").read_text())
    assert manifest["key"] == res.key
    assert manifest["command"] == list(res.command)
    assert manifest["compiler_id"] == res.compiler_id
    assert manifest["flags"] == list(DEFAULT_FLAGS)
    assert {"created", "emdyn_version"} <= manifest.keys()
    assert (res.path.parent / "tiny.h").read_text() == TINY_SOURCES["tiny.h"]
    assert _temp_dirs(tmp_path / "c") == []
    assert any("cache miss" in r.message for r in caplog.records)
    assert any("compiled tiny in" in r.message for r in caplog.records)


def test_cache_hit_runs_no_compiler(tmp_path, counting_cc, monkeypatch, caplog):
    cc, log = counting_cc
    first = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=cc)
    assert len(_compile_lines(log)) == 1
    before = log.read_text()

    caplog.set_level(logging.INFO, logger="emdyn.codegen")
    second = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=cc)
    assert second.cache_hit and second.compile_seconds == 0.0
    assert second.path == first.path and second.key == first.key
    assert second.command == first.command
    assert log.read_text() == before  # the wrapper never ran: not even an identity probe

    def no_subprocess(*args, **kwargs):
        raise AssertionError(f"subprocess.run called on a cache hit: {args}")

    monkeypatch.setattr(compiler.subprocess, "run", no_subprocess)
    third = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=cc)
    assert third.cache_hit
    assert _call_hypot(third.path) == pytest.approx(5.0)
    hits = [r.message for r in caplog.records if "cache hit" in r.message]
    assert len(hits) == 2 and str(first.path) in hits[0]


def test_compiler_identity_probed_once_per_process(counting_cc):
    cc, log = counting_cc
    cmd = resolve_compiler(cc)
    ident = compiler_identity(cmd)
    probes = log.read_text()
    assert "--version" in probes and "-dumpmachine" in probes
    assert compiler_identity(cmd) == ident
    assert log.read_text() == probes
    assert ident.endswith(subprocess.run([REAL_CC, "-dumpmachine"], check=True,
                                         capture_output=True, text=True).stdout.strip())


def test_key_deterministic_and_sensitive():
    base = {"compiler_id": "gcc 12 | x86_64", "flags": ("-O2", "-fPIC"), "emdyn_version": "0.1.0"}
    k0 = cache.compute_key(TINY_SOURCES, **base)
    assert k0 == cache.compute_key(dict(reversed(list(TINY_SOURCES.items()))), **base)
    assert k0 == cache.compute_key(dict(TINY_SOURCES), **base)
    variants = [
        cache.compute_key({**TINY_SOURCES, "tiny.c": TINY_SOURCES["tiny.c"] + " "}, **base),
        cache.compute_key({**TINY_SOURCES, "tiny.h": "/* edited */\n"}, **base),
        cache.compute_key({"other.h" if n == "tiny.h" else n: t
                           for n, t in TINY_SOURCES.items()}, **base),
        cache.compute_key(TINY_SOURCES, **{**base, "flags": ("-O3", "-fPIC")}),
        cache.compute_key(TINY_SOURCES, **{**base, "flags": ("-fPIC", "-O2")}),
        cache.compute_key(TINY_SOURCES, **{**base, "flags": ("-O2 -fPIC",)}),
        cache.compute_key(TINY_SOURCES, **{**base, "compiler_id": "gcc 13 | x86_64"}),
        cache.compute_key(TINY_SOURCES, **{**base, "emdyn_version": "0.2.0"}),
        cache.compute_key(TINY_SOURCES, **base, extra_headers={"0/x.h": ""}),
    ]
    assert len({k0, *variants}) == len(variants) + 1


def test_key_follows_flags_and_compiler_identity(tmp_path):
    a = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path)
    again = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path)
    assert again.key == a.key and again.cache_hit
    flagged = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path,
                                   flags=["-std=c99", "-O1"])
    assert flagged.key != a.key and not flagged.cache_hit
    assert flagged.path.parent != a.path.parent
    assert "-shared" in flagged.command and "-fPIC" in flagged.command

    # Same real compiler behind a wrapper that reports another version.
    fake = _write_script(tmp_path / "fake-cc", (
        'if [ "$1" = "--version" ]; then echo "fakecc 99.0"; exit 0; fi\n'
        f'exec "{REAL_CC}" "$@"\n'))
    other = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path,
                                 compiler=str(fake))
    assert other.compiler_id.startswith("fakecc 99.0")
    assert other.key != a.key
    assert _call_hypot(other.path) == pytest.approx(5.0)


def test_include_dir_headers_enter_key(tmp_path):
    inc = tmp_path / "inc"
    inc.mkdir()
    (inc / "scale.h").write_text("#define SCALE 2.0\n")
    src = {"s.c": '#include "scale.h"\ndouble scaled(double x) { return SCALE * x; }\n'}
    a = build_shared_library(src, name="s", cache_dir=tmp_path / "c", include_dirs=[inc])
    (inc / "scale.h").write_text("#define SCALE 3.0\n")
    b = build_shared_library(src, name="s", cache_dir=tmp_path / "c", include_dirs=[inc])
    assert a.key != b.key and not b.cache_hit
    lib = ctypes.CDLL(str(b.path))
    lib.scaled.restype = ctypes.c_double
    lib.scaled.argtypes = [ctypes.c_double]
    assert lib.scaled(1.0) == 3.0


def test_rebuild_always_recompiles(tmp_path, counting_cc, caplog):
    cc, log = counting_cc
    first = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=cc)
    old = ctypes.CDLL(str(first.path))
    old.tiny_hypot.restype = ctypes.c_double
    old.tiny_hypot.argtypes = [ctypes.c_double, ctypes.c_double]
    old_inode = first.path.stat().st_ino

    caplog.set_level(logging.INFO, logger="emdyn.codegen")
    forced = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=cc,
                                  rebuild="always")
    assert not forced.cache_hit and forced.key == first.key
    assert len(_compile_lines(log)) == 2
    assert any("rebuild forced" in r.message for r in caplog.records)
    # Replaced by rename, not rewritten in place: the loaded copy keeps working.
    assert forced.path.stat().st_ino != old_inode
    assert old.tiny_hypot(6.0, 8.0) == pytest.approx(10.0)
    assert build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path,
                                compiler=cc).cache_hit


def test_rebuild_never(tmp_path):
    with pytest.raises(CompileError) as info:
        build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, rebuild="never")
    text = str(info.value)
    assert "rebuild='auto'" in text and "libtiny.so" in text and "key " in text
    assert not list(tmp_path.iterdir())  # 'never' writes nothing, not even a lock file
    built = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path)
    reused = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path,
                                  rebuild="never")
    assert reused.cache_hit and reused.path == built.path


def test_invalid_arguments(tmp_path):
    with pytest.raises(ValueError, match="'auto', 'always', 'never'"):
        build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, rebuild="sometimes")
    with pytest.raises(ValueError, match="plain file name"):
        build_shared_library({"../evil.c": "int x;"}, name="tiny", cache_dir=tmp_path)
    with pytest.raises(ValueError, match="no C source"):
        build_shared_library({"only.h": ""}, name="tiny", cache_dir=tmp_path)
    with pytest.raises(ValueError, match="invalid library name"):
        build_shared_library(TINY_SOURCES, name="a/b", cache_dir=tmp_path)
    with pytest.raises(TypeError):
        build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, flags="-O2")
    with pytest.raises(ValueError, match="invalid library name"):  # a newline would reach file names
        build_shared_library(TINY_SOURCES, name="tiny\n", cache_dir=tmp_path)
    with pytest.raises(CompileError, match="cannot read the C compiler command"):
        build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler="'unbalanced")


def test_syntax_error_raises_with_diagnostics(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="emdyn.codegen")
    bad = {"bad.c": "double f(double x) { return x +; }\n"}
    with pytest.raises(CompileError) as info:
        build_shared_library(bad, name="bad", cache_dir=tmp_path)
    err = info.value
    assert "error:" in err.stderr and "bad.c:1" in err.stderr
    assert err.command and err.command[-1] == "-lm" and "bad.c" in err.command
    assert "error:" in str(err)
    assert _temp_dirs(tmp_path) == []
    assert not any(p.is_dir() for p in tmp_path.iterdir())  # nothing installed
    assert any("failed" in r.message for r in caplog.records)


#: Two sources calling each other: the library links only if both objects are in it.
TWO_SOURCES = {
    "a.h": "double a_twice(double x);\ndouble b_plus_one(double x);\n",
    "a.c": '#include "a.h"\ndouble a_twice(double x) { return 2.0 * b_plus_one(x) - 2.0; }\n',
    "b.c": '#include "a.h"\ndouble b_plus_one(double x) { return x + 1.0; }\n',
}


def test_several_sources_compile_one_object_each_then_link(tmp_path, counting_cc):
    cc, log = counting_cc
    res = build_shared_library(TWO_SOURCES, name="two", cache_dir=tmp_path, compiler=cc)
    lines = _compile_lines(log)
    assert sorted(line.split(" -c ")[1].split()[0] for line in lines if " -c " in line) == ["a.c", "b.c"]
    assert [c[c.index("-c") + 1] for c in res.compile_commands] == ["a.c", "b.c"]
    assert res.command[-3:] == ("a.o", "b.o", "-lm") and "-c" not in res.command
    lib = ctypes.CDLL(str(res.path))
    lib.a_twice.restype, lib.a_twice.argtypes = ctypes.c_double, [ctypes.c_double]
    assert lib.a_twice(3.0) == 6.0
    manifest = json.loads((res.path.parent / "manifest.json").read_text())
    assert manifest["compile_commands"] == [list(c) for c in res.compile_commands]
    hit = build_shared_library(TWO_SOURCES, name="two", cache_dir=tmp_path, compiler=cc)
    assert hit.cache_hit and hit.compile_commands == res.compile_commands


def test_error_in_one_of_several_sources_names_that_file(tmp_path):
    bad = {**TWO_SOURCES, "b.c": "double b_plus_one(double x) { return x +; }\n"}
    with pytest.raises(CompileError) as info:
        build_shared_library(bad, name="two", cache_dir=tmp_path)
    err = info.value
    assert "b.c:1" in err.stderr and "a.c" not in err.stderr
    assert err.command[err.command.index("-c") + 1] == "b.c"
    assert _temp_dirs(tmp_path) == [] and not any(p.is_dir() for p in tmp_path.iterdir())


def test_missing_compiler(tmp_path):
    with pytest.raises(CompileError, match="not found"):
        build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path,
                             compiler="emdyn-no-such-compiler")


def test_cc_environment_variable(tmp_path, counting_cc, monkeypatch):
    cc, log = counting_cc
    monkeypatch.setenv("CC", cc)
    res = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path)
    assert res.command[0] == cc
    assert len(_compile_lines(log)) == 1


def test_emdyn_cache_environment_variable(tmp_path, monkeypatch):
    monkeypatch.setenv("EMDYN_CACHE", str(tmp_path / "from-env"))
    res = build_shared_library(TINY_SOURCES, name="tiny")
    assert res.path.is_relative_to(tmp_path / "from-env")
    explicit = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path / "arg")
    assert explicit.path.is_relative_to(tmp_path / "arg")
    monkeypatch.delenv("EMDYN_CACHE")
    import platformdirs
    assert cache.resolve_cache_root(None) == Path(platformdirs.user_cache_dir("emdyn")).absolute()


def _corrupt_missing_manifest(entry_dir: Path) -> None:
    (entry_dir / "manifest.json").unlink()


def _corrupt_key_mismatch(entry_dir: Path) -> None:
    path = entry_dir / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["key"] = "0" * 64
    path.write_text(json.dumps(manifest))


def _corrupt_truncated_library(entry_dir: Path) -> None:
    lib = entry_dir / "libtiny.so"
    lib.write_bytes(lib.read_bytes()[:100])


def _corrupt_garbage_manifest(entry_dir: Path) -> None:
    (entry_dir / "manifest.json").write_text("{not json")


def _corrupt_missing_library(entry_dir: Path) -> None:
    (entry_dir / "libtiny.so").unlink()


@pytest.mark.parametrize("corrupt", [_corrupt_missing_manifest, _corrupt_key_mismatch,
                                     _corrupt_truncated_library, _corrupt_garbage_manifest,
                                     _corrupt_missing_library],
                         ids=lambda f: f.__name__.removeprefix("_corrupt_"))
def test_corrupt_entry_is_rebuilt(tmp_path, counting_cc, caplog, corrupt):
    cc, log = counting_cc
    first = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=cc)
    corrupt(first.path.parent)

    with pytest.raises(CompileError, match="rebuild='never'"):
        build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=cc,
                             rebuild="never")

    caplog.set_level(logging.INFO, logger="emdyn.codegen")
    again = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=cc)
    assert not again.cache_hit
    assert len(_compile_lines(log)) == 2
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert any("invalid" in r.message and "rebuilding" in r.message for r in warnings)
    assert _call_hypot(again.path) == pytest.approx(5.0)
    assert build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path,
                                compiler=cc).cache_hit


def _concurrent_worker(barrier, results, kwargs):
    """Child-process body: start together, build, report (or report the error)."""
    barrier.wait()
    try:
        res = build_shared_library(TINY_SOURCES, **kwargs)
    except CompileError as exc:  # reported to the parent, which fails the test
        results.put(("error", str(exc)))
    else:
        results.put(("ok", str(res.path), res.key, res.cache_hit))


def test_concurrent_builds_same_key(tmp_path):
    log = tmp_path / "cc.log"
    log.write_text("")
    slow_cc = _write_script(tmp_path / "slow-cc", (
        f'echo "$*" >> "{log}"\n'
        f'case " $* " in *" -o "*) sleep {CONCURRENT_COMPILE_DELAY_S};; esac\n'
        f'exec "{REAL_CC}" "$@"\n'))
    ctx = multiprocessing.get_context("spawn")
    barrier = ctx.Barrier(N_CONCURRENT)
    results = ctx.Queue()
    kwargs = {"name": "tiny", "cache_dir": str(tmp_path / "c"), "compiler": str(slow_cc)}
    procs = [ctx.Process(target=_concurrent_worker, args=(barrier, results, kwargs))
             for _ in range(N_CONCURRENT)]
    for p in procs:
        p.start()
    outcomes = [results.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(timeout=30)
        assert p.exitcode == 0

    assert all(o[0] == "ok" for o in outcomes), outcomes
    assert len({o[1] for o in outcomes}) == 1 and len({o[2] for o in outcomes}) == 1
    # The lock serialises builders: one compiles, the others find its library.
    assert sorted(o[3] for o in outcomes) == [False] + [True] * (N_CONCURRENT - 1)
    assert len(_compile_lines(log)) == 1
    path = Path(outcomes[0][1])
    assert _call_hypot(path, 5.0, 12.0) == pytest.approx(13.0)
    assert _temp_dirs(tmp_path / "c") == []
    entry = cache.CacheEntry(root=tmp_path / "c", name="tiny", key=outcomes[0][2])
    assert entry.check()[0] is not None


def test_every_word_of_the_compiler_command_and_its_program_file_enter_the_key(tmp_path):
    """CC="cc -DX=1" or a wrapper that adds flags and passes --version through reports
    the same version line as cc: the key must still differ."""
    plain = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=REAL_CC)
    worded = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path,
                                  compiler=f"{REAL_CC} -DTINY_EXTRA=1")
    assert worded.compiler_id == plain.compiler_id
    assert worded.key != plain.key and not worded.cache_hit
    wrapper = _write_script(tmp_path / "adds-flags-cc", f'exec "{REAL_CC}" -DTINY_WRAPPED "$@"\n')
    wrapped = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=str(wrapper))
    assert wrapped.compiler_id == plain.compiler_id
    assert wrapped.key not in (plain.key, worded.key) and not wrapped.cache_hit


def test_a_hung_compiler_is_stopped_with_its_children(tmp_path, monkeypatch):
    """The timeout kills the compiler's whole process group: a wrapper's child (here a
    sleep, in a real build gcc's cc1) used to run on as an orphan."""
    marker = tmp_path / "child-alive"
    hung = _write_script(tmp_path / "hung-cc", (
        f'case " $* " in *" -o "*) (sleep 3; touch "{marker}") & wait;; esac\n'
        f'exec "{REAL_CC}" "$@"\n'))
    monkeypatch.setenv("EMDYN_COMPILE_TIMEOUT", "1")
    started = time.monotonic()
    with pytest.raises(CompileError, match="did not finish within 1 s and was stopped"):
        build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=str(hung))
    assert time.monotonic() - started < 10
    time.sleep(3)
    assert not marker.exists()  # the child was killed with the driver
    for text, why in (("soon", "must be a number of seconds"), ("inf", "must be a number of seconds in (0, 86400]")):
        monkeypatch.setenv("EMDYN_COMPILE_TIMEOUT", text)
        with pytest.raises(CompileError, match=re.escape(f"EMDYN_COMPILE_TIMEOUT = '{text}' {why}")):
            build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=str(hung))


def test_a_hung_compiler_query_is_stopped(tmp_path, monkeypatch):
    """``--version`` runs before any cache lookup: a compiler that hangs there hung every
    compile(), cache hits too."""
    import emdyn.codegen.compiler as compiler_module

    hung = _write_script(tmp_path / "hung-query-cc", "sleep 30\n")
    monkeypatch.setattr(compiler_module, "PROBE_TIMEOUT_S", 1.0)
    with pytest.raises(CompileError, match="C compiler query did not answer within 1 s and was stopped"):
        build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=str(hung))


def test_a_library_that_is_none_is_never_cached(tmp_path):
    """A 'compiler' that exits 0 and writes junk as the library: it was cached, and every
    later run failed to load it with a raw OSError."""
    junk = _write_script(tmp_path / "junk-cc", (
        f'case " $* " in *" --version "*|*" -dumpmachine "*) exec "{REAL_CC}" "$@";; esac\n'
        'out=""; prev=""; for a in "$@"; do [ "$prev" = "-o" ] && out="$a"; prev="$a"; done\n'
        'echo junk > "$out"\n'))
    with pytest.raises(CompileError, match=r"tiny.* is no shared library \(it starts with b'junk'"):
        build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, compiler=str(junk))
    assert not list(tmp_path.glob("*/manifest.json"))


def test_a_builder_waiting_for_the_lock_says_so(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="emdyn.codegen")
    first = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path)
    entry = cache.CacheEntry(root=tmp_path, name="tiny", key=first.key)
    done = threading.Event()
    with cache.entry_lock(entry):  # as a concurrent builder would hold it
        worker = threading.Thread(target=lambda: (build_shared_library(
            TINY_SOURCES, name="tiny", cache_dir=tmp_path, rebuild="always"), done.set()))
        worker.start()
        deadline = time.monotonic() + 10
        while "waiting for a concurrent build of tiny" not in caplog.text and time.monotonic() < deadline:
            time.sleep(0.01)
        assert "waiting for a concurrent build of tiny" in caplog.text
        assert not done.is_set()
    worker.join(30)
    assert done.is_set()


def test_temporary_folders_of_an_interrupted_build_are_removed(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="emdyn.codegen")
    first = build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path)
    left = tmp_path / f"{cache.TEMP_PREFIX}{first.path.parent.name}-killed"
    left.mkdir()
    (left / "tiny.o").write_text("half")
    build_shared_library(TINY_SOURCES, name="tiny", cache_dir=tmp_path, rebuild="always")
    assert not left.exists() and "left by an interrupted build of tiny" in caplog.text


def test_an_unusable_cache_folder_is_a_clear_error(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    for root in (afile, afile / "sub"):
        with pytest.raises(CompileError, match=r"the cache folder .* is not usable .*set \$EMDYN_CACHE"):
            build_shared_library(TINY_SOURCES, name="tiny", cache_dir=root)
