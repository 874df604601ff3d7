"""C compiler driver with a content-addressed cache of shared libraries.

:func:`build_shared_library` turns a set of C sources (CasADi-generated model
code plus emdyn's C runtime) into ``lib<name>.so``, reusing a cached library
whenever the sources, compiler, flags and emdyn version are unchanged. See
:mod:`emdyn.codegen.cache` for the cache layout and its atomicity guarantees.
Every decision (hit, miss, forced rebuild, invalid entry) is logged on the
``emdyn.codegen`` logger.
"""

from __future__ import annotations

import concurrent.futures
import datetime
import functools
import logging
import os
import re
import shlex
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from emdyn._version import __version__
from emdyn.codegen import cache
from emdyn.errors import CompileError

#: Logger every build decision goes to.
LOGGER_NAME = "emdyn.codegen"

#: Compiler used when neither ``compiler=`` nor ``$CC`` is given.
FALLBACK_COMPILER = "cc"

#: Environment variable naming the C compiler, as make and setuptools read it.
COMPILER_ENV_VAR = "CC"

#: Flags a loadable shared library cannot do without; added to user-supplied
#: flag lists that lack them.
REQUIRED_FLAGS = ("-shared", "-fPIC")

#: Default compile flags, chosen by measurement: benchmarks/bench_compile_flags.py,
#: table in benchmarks/compile_flags.md (CasADi RNEA inverse dynamics + Jacobian of 3-, 6-
#: and 10-link chains, calls timed in C). CasADi emits one huge branch-free basic block
#: whose machine code overflows the L1 instruction cache, so a call is front-end bound and
#: the smallest code tends to run fastest:
#:   - -Os runs fastest of the portable levels; -O3 is no better than -O2.
#:   - -Os also compiles faster than -O2 (-O3 slower): register allocation of the huge
#:     block dominates compile time at every level >= -O1.
#:   - -O1 and -O0 compile faster than -Os but their calls are slower; a model is compiled
#:     once and called many times, so runtime outweighs that.
#:   - On small models every level >= -O1 is within noise.
#:   - -march=native helps -O2 on large models but barely helps -Os, and it makes the
#:     cached library non-portable: a cache folder shared over NFS or baked into a
#:     container would crash with SIGILL on an older CPU, and the key holds flags, not
#:     the CPU. Users who want it pass ``flags=``.
#: (benchmarks/README.md, "Design measurements: Model compile flags")
#: -fno-semantic-interposition: CasADi's helpers (casadi_sq, casadi_fmax, casadi_fabs,
#: casadi_log1p) are global functions, and in -fPIC code gcc must assume another library
#: may replace them, so without the flag every use is a call through the PLT, never
#: inlined. Nothing interposes them; with the flag they inline, which makes a simulation
#: faster with bitwise the same states (benchmarks/README.md, "Design measurements: No
#: semantic interposition"). clang accepts the flag too.
#: -fno-thread-jumps: CasADi reads every input as ``arg[i] ? arg[i][k] : 0``, one branch per
#: read, and gcc's jump threading over thousands of them in one function is superlinear: the
#: residual of a 1000-link chain (408 kB of C) took 281 s at -Os, 10 s without it, with
#: robot3's and the UR5's simulations as fast as before (benchmarks/README.md, "Design
#: measurements: No jump threading"). A gcc flag; compilers without it may warn.
#: No -ffast-math: it changes NaN/Inf semantics the integrator's checks rely on.
DEFAULT_FLAGS = ("-std=c99", "-fPIC", "-shared", "-Os", "-fno-semantic-interposition", "-fno-thread-jumps")

#: Libraries linked into every build: CasADi code calls sin, cos, sqrt, ...
LINK_LIBS = ("-lm",)

#: Accepted values of ``rebuild``.
REBUILD_MODES = ("auto", "always", "never")

#: A compiler command that runs longer than this [s] is stopped and the build fails, so
#: a hung compiler does not also hang every process waiting for this key's lock. It is
#: far above the compile time of the largest shipped model, the antenna
#: (benchmarks/README.md, "Design measurements: Compile timeout"); override with
#: $EMDYN_COMPILE_TIMEOUT.
COMPILE_TIMEOUT_S = 600.0
#: The largest $EMDYN_COMPILE_TIMEOUT accepted [s]: a day.
MAX_COMPILE_TIMEOUT_S = 86400.0
#: Seconds a compiler query (--version, -dumpmachine) may take.
PROBE_TIMEOUT_S = 60.0
COMPILE_TIMEOUT_ENV_VAR = "EMDYN_COMPILE_TIMEOUT"

#: First bytes of a shared library: ELF (Linux, BSD), Mach-O 64 and 32 bit, either byte order.
SHARED_LIBRARY_MAGIC = (b"\x7fELF", b"\xcf\xfa\xed\xfe", b"\xfe\xed\xfa\xcf", b"\xce\xfa\xed\xfe",
                        b"\xfe\xed\xfa\xce")

#: Suffixes of sources handed to the compiler; everything else (headers) is
#: only written beside them.
C_SUFFIXES = (".c",)

#: Suffix of headers hashed from ``include_dirs``.
HEADER_SUFFIXES = (".h",)


@dataclass(frozen=True)
class BuildResult:
    """Outcome of :func:`build_shared_library`.

    Attributes
    ----------
    path : pathlib.Path
        Absolute path of ``lib<name>.so``; pass it to ``ctypes.CDLL``.
    key : str
        sha256 hex digest of everything the library depends on.
    cache_hit : bool
        True if a cached library was used and no compiler ran.
    compile_seconds : float
        Wall time of the compile in this call; 0.0 on a cache hit.
    command : tuple of str
        Compiler command that produced the library (from the manifest on a hit).
        It runs inside the build folder, so source and output names are relative.
    compiler_id : str
        Compiler identity that entered the key.
    compile_commands : tuple of tuple of str
        With several ``.c`` sources: the per-file ``-c`` commands that ran (in parallel)
        before ``command`` linked their objects; empty for a single source.
    """

    path: Path
    key: str
    cache_hit: bool
    compile_seconds: float
    command: tuple[str, ...]
    compiler_id: str
    compile_commands: tuple[tuple[str, ...], ...] = ()


def resolve_compiler(compiler: str | None = None) -> tuple[str, ...]:
    """Compiler command: ``compiler``, else ``$CC``, else ``cc``.

    The value is split like a shell word list, so ``CC="ccache gcc"`` works.
    The program is resolved to an absolute path so that the identity probed and
    the program run are the same file.

    Parameters
    ----------
    compiler : str or None

    Returns
    -------
    tuple of str
        Absolute program path followed by any extra words.

    Raises
    ------
    CompileError
        If the program cannot be found.
    """
    source = "compiler="
    text = compiler
    if text is None:
        text = os.environ.get(COMPILER_ENV_VAR, "").strip() or None
        source = f"${COMPILER_ENV_VAR}"
    if text is None:
        text = FALLBACK_COMPILER
        source = "the default"
    try:
        words = shlex.split(text)
    except ValueError as exc:  # an unbalanced quote
        raise CompileError(f"cannot read the C compiler command {text!r} (from {source}): {exc}") from None
    if not words:
        raise CompileError(f"empty C compiler command from {source}")
    program = shutil.which(words[0])
    if program is None:
        raise CompileError(
            f"C compiler {words[0]!r} (from {source}) not found; install a C compiler "
            f"(gcc or clang), or pass compiler= or set ${COMPILER_ENV_VAR} to one")
    return (str(Path(program).absolute()), *words[1:])


def _run_probe(command: list[str]) -> str:
    """Run a compiler query and return its stdout, raising CompileError on failure (or
    after PROBE_TIMEOUT_S: a hung compiler would hang every compile() at this query)."""
    try:
        proc = _run_killing_group(command, timeout=PROBE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise CompileError(f"C compiler query did not answer within {PROBE_TIMEOUT_S:g} s and was stopped",
                           command) from None
    except OSError as exc:
        raise CompileError(f"could not run C compiler: {exc}", command) from exc
    if proc.returncode != 0:
        raise CompileError(f"C compiler query failed with exit status {proc.returncode}",
                           command, proc.stderr)
    return proc.stdout


@functools.cache
def compiler_identity(compiler: tuple[str, ...]) -> str:
    """Identity of a compiler: first line of ``--version`` plus ``-dumpmachine``.

    Cached per compiler command for the life of the process, so a cache hit
    runs no subprocess at all. A compiler upgraded in place while a process
    runs is picked up by the next process.

    Parameters
    ----------
    compiler : tuple of str
        As returned by :func:`resolve_compiler`.

    Returns
    -------
    str
        E.g. ``"(Debian 12.2.0-14) 12.2.0 | x86_64-linux-gnu"`` (gcc's own name
        left out of its version line).
    """
    version_lines = _run_probe([*compiler, "--version"]).strip().splitlines()
    version = version_lines[0].strip() if version_lines else ""
    # gcc starts the line with the name it was called by, "cc (Debian 12.2.0-14) 12.2.0":
    # with it, cc, gcc and gcc-12, one program (the fingerprint hashes its file), would be
    # three keys
    version = re.sub(r"^\S+ (?=\()", "", version)
    machine = _run_probe([*compiler, "-dumpmachine"]).strip()
    if not version:
        raise CompileError(f"C compiler {compiler[0]} printed no version", [*compiler, "--version"])
    return f"{version} | {machine}"


@functools.cache
def compiler_fingerprint(compiler: tuple[str, ...]) -> str:
    """What of a compiler command enters the cache key besides :func:`compiler_identity`:
    the program file's content hash and every further word of the command.

    The version line alone does not tell ``CC="gcc -m32"`` from ``gcc``, nor a wrapper
    script that adds flags and passes ``--version`` through. Hashed once per process, at a
    cost negligible next to a compile (benchmarks/README.md, "Design measurements: Cache
    hashing cost").
    """
    program = Path(compiler[0]).resolve()
    try:
        digest = cache.file_sha256(program)[:16]
    except OSError as exc:
        raise CompileError(f"cannot read the C compiler {program}: {exc.strerror}", list(compiler)) from None
    return f"program {program} sha256 {digest} | words {shlex.join(compiler[1:])}"


def resolve_flags(flags: Sequence[str] | None) -> tuple[str, ...]:
    """The flag list a build uses: ``DEFAULT_FLAGS`` or ``flags`` plus required ones.

    Parameters
    ----------
    flags : sequence of str or None
        Replaces :data:`DEFAULT_FLAGS` entirely when given (so an optimisation
        level or ``-std`` can be changed); :data:`REQUIRED_FLAGS` missing from
        it are appended because without them no loadable library results.
    """
    if flags is None:
        return tuple(DEFAULT_FLAGS)
    if isinstance(flags, str):
        raise TypeError("flags must be a sequence of strings such as ['-O2'], not one string")
    chosen = tuple(flags)
    return chosen + tuple(f for f in REQUIRED_FLAGS if f not in chosen)


def _include_headers(include_dirs: Sequence[Path]) -> dict[str, str]:
    """Text of every header directly inside ``include_dirs``, for the key.

    Hashing these means editing a runtime header invalidates the cache. The
    label is the folder's position plus the file name, not the absolute
    path, so an identical tree in another location (a fresh checkout, a temp
    folder) still hits.
    """
    headers = {}
    for index, folder in enumerate(include_dirs):
        if not folder.is_dir():
            raise CompileError(f"include folder {folder} does not exist")
        for path in sorted(folder.iterdir()):
            if path.suffix in HEADER_SUFFIXES and path.is_file():
                headers[f"{index}/{path.name}"] = path.read_text(encoding="utf-8")
    return headers


def build_shared_library(
    sources: Mapping[str, str] | Callable[[], Mapping[str, str]],
    *,
    name: str,
    inputs_key: str | None = None,
    include_dirs: Sequence[str | os.PathLike] = (),
    flags: Sequence[str] | None = None,
    cache_dir: Path | str | None = None,
    rebuild: str = "auto",
    compiler: str | None = None,
    logger: logging.Logger | None = None,
) -> BuildResult:
    """Compile ``sources`` into ``lib<name>.so``, or reuse the cached library.

    Parameters
    ----------
    sources : mapping of str to str, or a function returning one
        File name (``"model.c"``, ``"bdf.h"``, ...) to text. All are written
        into one folder; files ending in ``.c`` are compiled, the rest (headers)
        are only there to be included. All of them enter the cache key, unless
        ``inputs_key`` is given: then a function is called only to compile.
    name : str
        Library name; the file is ``lib<name>.so``.
    inputs_key : str, optional
        A digest of everything the sources are made from (emdyn's code and the model,
        :func:`emdyn.codegen.build.model_inputs_digest`): it keys the cache instead
        of the sources' text, so a cache hit needs no sources at all.
    include_dirs : sequence of path-like
        Extra ``-I`` folders. Headers directly inside them enter the key.
    flags : sequence of str, optional
        Compile flags replacing :data:`DEFAULT_FLAGS` (``-shared -fPIC`` are
        added if missing). ``-lm`` is always linked.
    cache_dir : path-like, optional
        Cache root; default ``$EMDYN_CACHE``, else the per-user cache folder.
    rebuild : {"auto", "always", "never"}
        ``"auto"`` reuses a valid cached library and compiles otherwise;
        ``"always"`` compiles and atomically replaces any cached one;
        ``"never"`` only reuses and raises CompileError on a miss.
    compiler : str, optional
        C compiler command; default ``$CC``, else ``cc``.
    logger : logging.Logger, optional
        Where decisions are logged; default the ``emdyn.codegen`` logger.

    Returns
    -------
    BuildResult

    Raises
    ------
    ValueError
        On an invalid ``rebuild``, ``name`` or source name, or no ``.c`` source.
    CompileError
        If the compiler is missing or fails (with its full stderr and the
        command), or ``rebuild="never"`` finds no valid library.

    Notes
    -----
    A process that already loaded ``lib<name>.so`` from this path and rebuilds
    it with ``rebuild="always"`` keeps the old code if it loads the path again:
    the dynamic loader reuses an already-loaded object of the same path.
    """
    log = logger if logger is not None else logging.getLogger(LOGGER_NAME)
    if rebuild not in REBUILD_MODES:
        raise ValueError(f"rebuild={rebuild!r} is invalid; valid values are "
                         + ", ".join(repr(m) for m in REBUILD_MODES))
    cache.validate_name(name)
    if inputs_key is None:
        sources = _checked_sources(sources() if callable(sources) else sources)
    elif not callable(sources):
        sources = _checked_sources(sources)

    compiler_cmd = resolve_compiler(compiler)
    compiler_id = compiler_identity(compiler_cmd)
    all_flags = resolve_flags(flags)
    includes = [Path(d).expanduser().absolute() for d in include_dirs]
    keyed = {"<inputs>": inputs_key} if inputs_key is not None else sources
    key = cache.compute_key(keyed, compiler_id=f"{compiler_id} | {compiler_fingerprint(compiler_cmd)}",
                            flags=all_flags,
                            emdyn_version=__version__,
                            extra_headers=_include_headers(includes))
    root = cache.resolve_cache_root(cache_dir)
    entry = cache.CacheEntry(root=root, name=name, key=key)

    if rebuild != "always":
        # Lock-free fast path: installs are atomic and the manifest lands last,
        # so a valid manifest means a complete library.
        manifest, reason = entry.check()
        if manifest is not None:
            return _hit(entry, manifest, compiler_id, log, "")
        if rebuild == "never":  # decided without the lock: 'never' writes nothing to the cache
            log.info("cache miss for %s (key %s) with rebuild='never': %s", name, key[:16], reason)
            raise CompileError(
                f"no valid cached library for {name!r}: looked for {entry.library} "
                f"(key {key}) and found {reason}; rebuild='never' forbids compiling. "
                "Use rebuild='auto' (`--rebuild auto` on the command line) to build it.")

    cache.make_root(root)
    with cache.entry_lock(entry, on_wait=lambda: log.info(
            "waiting for a concurrent build of %s (key %s) to finish", name, key[:16])):
        if rebuild == "always":
            log.info("rebuild forced (rebuild='always') for %s (key %s): compiling into %s",
                     name, key[:16], entry.folder)
        else:
            # Re-check under the lock: another process may have finished this
            # very build while we waited, or been mid-install when we looked.
            manifest, reason = entry.check()
            if manifest is not None:
                return _hit(entry, manifest, compiler_id, log,
                            " (installed by a concurrent builder)")
            if reason == cache.NO_ENTRY:
                log.info("cache miss for %s (key %s): compiling into %s", name, key[:16],
                         entry.folder)
            else:
                log.warning("cache entry %s is invalid (%s): rebuilding", entry.folder, reason)
        if callable(sources):  # keyed by its inputs: the sources are made only now, to compile
            sources = _checked_sources(sources())
        c_files = sorted(n for n in sources if n.endswith(C_SUFFIXES))
        return _compile_and_install(entry, sources, c_files, compiler_cmd, compiler_id,
                                    all_flags, includes, log)


def _checked_sources(sources: Mapping[str, str]) -> Mapping[str, str]:
    cache.validate_source_names(sources)
    if not any(n.endswith(C_SUFFIXES) for n in sources):
        raise ValueError(f"no C source among {sorted(sources)}; at least one name must end "
                         "in '.c'")
    return sources


def _hit(entry: cache.CacheEntry, manifest: dict, compiler_id: str, log: logging.Logger,
         note: str) -> BuildResult:
    """BuildResult of a valid cached entry, logged."""
    log.info("cache hit for %s (key %s)%s: %s", entry.name, entry.key[:16], note, entry.library)
    return BuildResult(path=entry.library, key=entry.key, cache_hit=True, compile_seconds=0.0,
                       command=tuple(manifest.get("command", ())), compiler_id=compiler_id,
                       compile_commands=tuple(tuple(c) for c in manifest.get("compile_commands", ())))


def _compile_and_install(entry: cache.CacheEntry, sources: Mapping[str, str],
                         c_files: list[str], compiler_cmd: tuple[str, ...], compiler_id: str,
                         flags: tuple[str, ...], includes: list[Path],
                         log: logging.Logger) -> BuildResult:
    """Compile in a private temporary folder in the cache root, then install atomically.
    Called with the entry's lock held: temporary folders of this key left by a builder
    that died (killed mid-compile) are removed first."""
    for stale in cache.stale_temp_dirs(entry):
        shutil.rmtree(stale, ignore_errors=True)
        log.info("removed %s, left by an interrupted build of %s", stale, entry.name)
    # Inside the cache root, so the final os.replace never crosses file systems
    # (a cross-device move would be a copy, and a reader could see it half done).
    build_dir = Path(tempfile.mkdtemp(prefix=f"{cache.TEMP_PREFIX}{entry.folder.name}-",
                                      dir=entry.root))
    try:
        for src_name, text in sources.items():
            (build_dir / src_name).write_text(text, encoding="utf-8")
        lib_name = cache.library_file_name(entry.name)
        # Relative names with cwd=build_dir: diagnostics read "model.c:3:1: error"
        # and the recorded commands are the same for every build of this key.
        include_flags = [f"-I{d}" for d in includes]
        if len(c_files) == 1:
            compile_commands = []
            command = [*compiler_cmd, *flags, *include_flags, "-o", lib_name, *c_files, *LINK_LIBS]
        else:
            # One object per file, compiled side by side, then one link (gcc compiles the
            # files of one command one after another): on several cores a cold build of a
            # model or of the runtime takes much less wall time
            # (benchmarks/README.md, "Design measurements: Parallel compile").
            objects = [_object_name(f) for f in c_files]
            compile_commands = [[*compiler_cmd, *flags, *include_flags, "-c", f, "-o", o]
                                for f, o in zip(c_files, objects)]
            command = [*compiler_cmd, *flags, "-o", lib_name, *objects, *LINK_LIBS]
        start = time.perf_counter()
        diagnostics = []

        def check(cmd, proc):
            if proc.returncode != 0:
                # Logged as a decision only; the raised error carries the diagnostics.
                log.info("compiling %s failed after %.2f s (exit status %d)", entry.name,
                         time.perf_counter() - start, proc.returncode)
                raise CompileError(
                    f"C compiler failed with exit status {proc.returncode} building {entry.name!r}",
                    cmd, proc.stderr)
            if proc.stderr.strip():
                diagnostics.append(proc.stderr.rstrip())

        for cmd, proc in zip(compile_commands, _run_parallel(compile_commands, build_dir)):
            check(cmd, proc)
        check(command, _run_one(command, build_dir))
        seconds = time.perf_counter() - start
        if not (build_dir / lib_name).is_file():
            raise CompileError(f"C compiler exited 0 but wrote no {lib_name}", command,
                               "\n".join(diagnostics))
        with open(build_dir / lib_name, "rb") as fh:
            magic = fh.read(4)
        if magic not in SHARED_LIBRARY_MAGIC:  # never cache what cannot be loaded (it would hit for good)
            raise CompileError(f"C compiler exited 0 but {lib_name} is no shared library (it starts with "
                               f"{magic!r}; ELF or Mach-O expected)", command, "\n".join(diagnostics))
        if diagnostics:
            log.warning("compiler diagnostics for %s:\n%s", entry.name, "\n".join(diagnostics))
        cache.write_manifest(build_dir / cache.MANIFEST_NAME, {
            "format_version": cache.FORMAT_VERSION,
            "key": entry.key,
            "name": entry.name,
            "library": lib_name,
            "library_sha256": cache.file_sha256(build_dir / lib_name),
            "command": command,
            "compile_commands": compile_commands,
            "compiler_id": compiler_id,
            "flags": list(flags),
            "sources": sorted(sources),
            "compile_seconds": round(seconds, 6),
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(),
            "emdyn_version": __version__,
        })
        # Library before sources: the sources are informational, the library
        # is what matters once the manifest lands.
        cache.clear_for_install(entry, [lib_name, *sorted(sources)])
        cache.install(build_dir, entry, [lib_name, *sorted(sources)])
    except OSError as exc:  # writing the sources, the manifest or the install: a full disk, say
        raise CompileError(f"cannot write the build of {entry.name!r} in the cache {entry.root}: "
                           f"{exc.strerror or exc}") from exc
    finally:
        # ignore_errors: a cleanup failure must not mask the build's own outcome;
        # it is reported below instead of passing silently.
        shutil.rmtree(build_dir, ignore_errors=True)
        if build_dir.exists():
            log.warning("could not remove temporary build folder %s", build_dir)
    log.info("compiled %s in %.2f s: %s", entry.name, seconds, entry.library)
    return BuildResult(path=entry.library, key=entry.key, cache_hit=False,
                       compile_seconds=seconds, command=tuple(command), compiler_id=compiler_id,
                       compile_commands=tuple(tuple(c) for c in compile_commands))


def _object_name(c_file: str) -> str:
    """``model.c`` -> ``model.o`` (source names are plain file names, see cache)."""
    return c_file[: -len(".c")] + ".o"


def parallel_jobs() -> int:
    """Compilers run at once: the CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def compile_timeout() -> float:
    """Seconds one compiler command may run: $EMDYN_COMPILE_TIMEOUT, else COMPILE_TIMEOUT_S."""
    text = os.environ.get(COMPILE_TIMEOUT_ENV_VAR, "").strip()
    if not text:
        return COMPILE_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value <= MAX_COMPILE_TIMEOUT_S:  # (inf or 1e300 would overflow the wait)
        raise CompileError(f"${COMPILE_TIMEOUT_ENV_VAR} = {text!r} must be a number of seconds in "
                           f"(0, {MAX_COMPILE_TIMEOUT_S:g}]")
    return value


def _run_killing_group(command: list[str], *, timeout: float, cwd=None) -> subprocess.CompletedProcess:
    """``subprocess.run(command)`` in a session of its own; on the timeout the whole process
    group is killed, not only the driver (gcc's cc1 and as, or a wrapper script's children,
    would run on as orphans), and TimeoutExpired is raised with what it wrote."""
    with subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd,
                          start_new_session=True) as proc:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            out, err = proc.communicate()
            raise subprocess.TimeoutExpired(command, timeout, out, err) from None
        except BaseException:  # Ctrl-C: in a session of its own the compiler did not get it
            _kill_group(proc)
            raise
    return subprocess.CompletedProcess(command, proc.returncode, out, err)


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the process group that ``proc`` leads."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:  # (the group ended just now)
        pass


def _run_one(command: list[str], cwd: Path) -> subprocess.CompletedProcess:
    timeout = compile_timeout()
    try:
        return _run_killing_group(command, timeout=timeout, cwd=cwd)
    except subprocess.TimeoutExpired as exc:
        raise CompileError(f"C compiler did not finish within {timeout:g} s and was stopped (raise "
                           f"${COMPILE_TIMEOUT_ENV_VAR} for a slower machine)", command, exc.stderr or "") from None
    except OSError as exc:
        raise CompileError(f"could not run C compiler: {exc}", command) from exc


def _run_parallel(commands: list[list[str]], cwd: Path) -> list[subprocess.CompletedProcess]:
    """Run ``commands`` at most :func:`parallel_jobs` at a time; results in their order.

    Every command runs to its end even after one fails, so the error reported is that of
    the first failing file in source order, the same whatever the scheduling."""
    if len(commands) <= 1 or parallel_jobs() == 1:
        return [_run_one(c, cwd) for c in commands]
    with concurrent.futures.ThreadPoolExecutor(max_workers=parallel_jobs()) as pool:
        return list(pool.map(lambda c: _run_one(c, cwd), commands))
