"""Content-addressed cache of compiled model libraries.

An entry's key digests what the library is built from: the sources' text, or, for a
model, what its sources are made from (:func:`emdyn.codegen.build.model_inputs_digest`:
emdyn's code and the model), so that a hit needs no code generation. Layout of one entry
(``key`` is a sha256 hex digest)::

    <cache root>/<name>-<key[:16]>/
        lib<name>.so      the library
        manifest.json     key, command, compiler id, flags, times, library digest
        <sources>         the exact C the library was built from, for inspection

The manifest is the commit marker of an entry: it is installed last, and an
entry counts as valid only when its manifest parses, names the expected key and
format version, and the library on disk has the digest the manifest records.
Files are installed by ``os.replace`` from a temporary folder on the same file
system, so every name in an entry always refers to a complete file. Builders
of one key hold an advisory lock (``<root>/.<name>-<key[:16]>.lock``) from the
final validity check to the install, so concurrent builders do not compile
twice or interleave their files; readers of a valid entry need no lock.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import shutil
import stat
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import platformdirs

from emdyn.errors import CompileError

#: Bumped whenever the key recipe, the layout or the manifest schema changes,
#: so libraries cached by an older emdyn are rebuilt instead of misread.
FORMAT_VERSION = 2

#: Environment variable overriding the per-user cache folder.
CACHE_ENV_VAR = "EMDYN_CACHE"

#: Application name handed to platformdirs for the default cache folder.
APP_NAME = "emdyn"

#: File name of an entry's manifest.
MANIFEST_NAME = "manifest.json"

#: Hex digits of the key that name an entry folder: 64 bits keep accidental
#: collisions out of reach while the folder names stay readable. The full key
#: is in the manifest and is what validity is checked against.
KEY_PREFIX_LEN = 16

#: Prefix of temporary build folders inside the cache root. The leading dot
#: keeps them out of the way of anyone listing entries.
TEMP_PREFIX = ".tmp-"

#: Allowed library names: they become file names and C-ish identifiers.
_NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")  # used with fullmatch: no trailing newline

#: Reason :meth:`CacheEntry.check` gives when the entry folder does not exist.
NO_ENTRY = "no cache entry"

#: Bytes read at a time when hashing a library.
_HASH_CHUNK = 1 << 16


def validate_name(name: str) -> str:
    """Return ``name`` if it is usable as a library name, else raise ValueError."""
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise ValueError(
            f"invalid library name {name!r}: use letters, digits, '_', '.', '-' "
            "and start with a letter, digit or '_'")
    return name


def validate_source_names(names: Iterable[str]) -> None:
    """Raise ValueError unless every source name is a plain file name."""
    for n in names:
        if not isinstance(n, str) or not n or os.sep in n or "/" in n or n in (".", ".."):
            raise ValueError(f"invalid source name {n!r}: must be a plain file name such as "
                             "'model.c' or 'bdf.h', without folders")
        if n == MANIFEST_NAME:
            raise ValueError(f"source name {n!r} is reserved for the cache manifest")


def resolve_cache_root(cache_dir: Path | str | None) -> Path:
    """The cache root folder: argument, else ``$EMDYN_CACHE``, else the user cache.

    Parameters
    ----------
    cache_dir : path-like or None
        Explicit folder; wins over everything else.

    Returns
    -------
    pathlib.Path
        Absolute path (not created here).
    """
    if cache_dir is not None:
        return Path(cache_dir).expanduser().absolute()
    env = os.environ.get(CACHE_ENV_VAR, "").strip()
    if env:
        return Path(env).expanduser().absolute()
    return Path(platformdirs.user_cache_dir(APP_NAME)).absolute()


def feed_text(hasher, text: str) -> None:
    """Hash ``text`` length-prefixed, so no two field sequences collide by concatenation."""
    data = text.encode("utf-8")
    hasher.update(f"{len(data)}:".encode("ascii"))
    hasher.update(data)


def compute_key(sources: Mapping[str, str], *, compiler_id: str, flags: Sequence[str],
                emdyn_version: str, extra_headers: Mapping[str, str] | None = None) -> str:
    """Deterministic sha256 hex digest identifying one build.

    Parameters
    ----------
    sources : mapping of str to str
        File name to text; hashed in name order so dict order does not matter.
    compiler_id : str
        Compiler identity (version line and target triple).
    flags : sequence of str
        The complete flag list in command order (order can matter to a compiler).
    emdyn_version : str
        Version of emdyn, so an upgrade never reuses libraries built for another
        runtime ABI.
    extra_headers : mapping of str to str, optional
        Headers found in include folders (label to text), hashed in label order.

    Returns
    -------
    str
        64 hex digits.
    """
    h = hashlib.sha256()
    feed_text(h, f"emdyn-codegen-cache-format-{FORMAT_VERSION}")
    feed_text(h, emdyn_version)
    feed_text(h, compiler_id)
    feed_text(h, f"flags:{len(flags)}")
    for flag in flags:
        feed_text(h, flag)
    feed_text(h, f"sources:{len(sources)}")
    for src_name in sorted(sources):
        feed_text(h, src_name)
        feed_text(h, sources[src_name])
    headers = extra_headers or {}
    feed_text(h, f"include-headers:{len(headers)}")
    for label in sorted(headers):
        feed_text(h, label)
        feed_text(h, headers[label])
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(_HASH_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class CacheEntry:
    """Paths of one cache entry.

    Attributes
    ----------
    root : pathlib.Path
        Cache root folder.
    name : str
        Library name.
    key : str
        Full build key.
    """

    root: Path
    name: str
    key: str

    @property
    def folder(self) -> Path:
        """Entry folder ``<root>/<name>-<key[:16]>``."""
        return self.root / f"{self.name}-{self.key[:KEY_PREFIX_LEN]}"

    @property
    def library(self) -> Path:
        """Path of ``lib<name>.so`` inside the entry."""
        return self.folder / library_file_name(self.name)

    @property
    def manifest(self) -> Path:
        """Path of the entry's manifest."""
        return self.folder / MANIFEST_NAME

    def check(self) -> tuple[dict | None, str]:
        """Return ``(manifest, "")`` if the entry is valid, else ``(None, reason)``.

        Valid means: manifest present and parseable, same format version and
        key, library present with the digest the manifest records. The digest
        check catches a truncated or foreign ``.so`` that a size or existence
        check would let through; hashing a model library costs little next to
        loading it (benchmarks/README.md, "Design measurements: Cache hashing cost").
        """
        if not self.folder.is_dir():
            return None, NO_ENTRY
        # a tampered entry (a FIFO, a symlink to /dev/zero, a folder in a file's place) would
        # hang the read or never be repaired: only regular files count, and are read
        for path, what in ((self.manifest, "manifest"), (self.library, "library")):
            problem = _not_a_regular_file(path)
            if problem:
                return None, f"{what} {path} {problem}"
        try:
            manifest = json.loads(self.manifest.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            return None, f"manifest {self.manifest} unreadable ({exc})"
        if not isinstance(manifest, dict):
            return None, f"manifest {self.manifest} is not a JSON object"
        shape = _manifest_shape_problem(manifest)
        if shape:
            return None, f"manifest {self.manifest} {shape}"
        if manifest.get("format_version") != FORMAT_VERSION:
            return None, (f"manifest format version {manifest.get('format_version')!r} "
                          f"!= {FORMAT_VERSION}")
        if manifest.get("key") != self.key:
            return None, f"manifest key {manifest.get('key')!r} does not match {self.key}"
        try:
            digest = file_sha256(self.library)
        except OSError as exc:
            return None, f"library {self.library} unreadable ({exc})"
        if digest != manifest.get("library_sha256"):
            return None, f"library {self.library} does not match the digest in the manifest"
        return manifest, ""


#: The manifest's fields a hit reads, and their JSON types.
_MANIFEST_FIELDS = {"format_version": int, "key": str, "library_sha256": str, "command": list,
                    "compile_commands": list}


def _manifest_shape_problem(manifest: dict) -> str:
    """What is wrong with the types of the fields a hit reads ("" if nothing): a manifest
    with ``"command": 5`` was a TypeError in the middle of a hit."""
    for field, kind in _MANIFEST_FIELDS.items():
        if not isinstance(manifest.get(field), kind) or isinstance(manifest.get(field), bool):
            return f"has no {kind.__name__} '{field}'"
    commands = [manifest["command"], *manifest["compile_commands"]]
    if not all(isinstance(c, list) and all(isinstance(w, str) for w in c) for c in commands):
        return "has commands that are not lists of text"
    return ""


def _not_a_regular_file(path: Path) -> str:
    """Why ``path`` is not a regular file of its own ("" if it is one)."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return "missing"
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    if stat.S_ISLNK(mode):
        return "is a symbolic link"
    if not stat.S_ISREG(mode):
        return "is not a regular file"
    return ""


def clear_for_install(entry: CacheEntry, file_names) -> None:
    """Remove what stands where ``install`` puts a file of ``entry`` but is no regular file
    (a folder, a FIFO, a symbolic link): os.replace cannot replace a folder, and the entry
    would never be repaired. Called with the entry's lock held."""
    for name in (*file_names, MANIFEST_NAME):
        path = entry.folder / name
        if _not_a_regular_file(path) not in ("", "missing"):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()


def library_file_name(name: str) -> str:
    """File name of the shared library for ``name``."""
    return f"lib{name}.so"


def write_manifest(path: Path, manifest: Mapping) -> None:
    """Write ``manifest`` as stable, human-readable JSON."""
    path.write_text(json.dumps(dict(manifest), indent=2, sort_keys=True) + "\n",
                    encoding="utf-8")


def install(build_dir: Path, entry: CacheEntry, file_names: Sequence[str]) -> None:
    """Move finished files from ``build_dir`` into ``entry``, manifest last.

    Each ``os.replace`` is atomic on POSIX within one file system (the build
    folder is created inside the cache root for that reason), so a reader sees
    either the old complete file or the new complete one, never a partial one.
    Replacing a ``.so`` that another process has loaded is safe: that process
    keeps its mapping of the old inode (writing into the file in place would
    crash it). The manifest goes last because it is the validity marker: once
    it names this key, the library it describes is already in place. Callers
    hold :func:`entry_lock` so two writers never interleave their files.

    Parameters
    ----------
    build_dir : pathlib.Path
        Folder holding the finished files and ``manifest.json``.
    entry : CacheEntry
        Destination entry; its folder is created if missing.
    file_names : sequence of str
        Files to install besides the manifest.
    """
    entry.folder.mkdir(parents=True, exist_ok=True)
    for file_name in file_names:
        os.replace(build_dir / file_name, entry.folder / file_name)
    os.replace(build_dir / MANIFEST_NAME, entry.manifest)


def make_root(root: Path) -> None:
    """Create the cache root, or CompileError saying why it is not usable."""
    try:
        root.mkdir(parents=True, exist_ok=True)
        if not os.access(root, os.W_OK):
            raise PermissionError(13, "permission denied", str(root))
    except OSError as exc:
        raise CompileError(f"the cache folder {root} is not usable ({exc.strerror or exc}); set "
                           f"${CACHE_ENV_VAR} to a writable folder or pass cache_dir=") from None


def stale_temp_dirs(entry: CacheEntry) -> list[Path]:
    """Temporary build folders of ``entry`` in the cache root. Only the holder of the
    entry's lock makes them, so, with the lock held, any found are from a dead builder."""
    prefix = f"{TEMP_PREFIX}{entry.folder.name}-"
    return sorted(p for p in entry.root.glob(f"{prefix}*") if p.is_dir())


@contextlib.contextmanager
def entry_lock(entry: CacheEntry, on_wait=None) -> Iterator[None]:
    """Hold an exclusive advisory lock on ``entry`` for the ``with`` body.

    Serialises builders of one key across threads and processes, so the second
    of two concurrent builders waits and then finds the first one's library
    instead of compiling again and interleaving its files with it. Readers of a
    valid entry never take the lock; atomic installs make that safe. The lock
    is released by the kernel if the holder dies. Lock files are tiny and are
    never deleted: unlinking a lock file while another process waits on it
    would let a third process lock a different inode under the same name.
    ``on_wait`` is called (to log it) when the lock is held by another builder.
    """
    make_root(entry.root)
    lock_path = entry.root / f".{entry.folder.name}.lock"
    with open(lock_path, "a+b") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # another builder holds it: say so, then wait
            if on_wait is not None:
                on_wait()
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
