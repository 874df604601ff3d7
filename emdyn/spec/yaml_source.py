"""Safe YAML loading that remembers where every value came from.

PyYAML's safe loader gives plain Python data but forgets line numbers, and silently
keeps the last of two duplicate keys. Specs need both: every error names file, line and
field. So the document is composed into nodes with :class:`SpecLoader` (``yaml.SafeLoader``:
no Python object construction, no tags beyond the YAML core schema, whose plain scalars
it reads by YAML 1.2) and converted here into plain data plus a table
``{field path: line}``.
"""

from __future__ import annotations

import math
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from emdyn.errors import SpecError, SpecIssue

Path_ = tuple  # a field path: a tuple of str keys and int indices


@dataclass
class Document:
    """Plain data of one YAML file and the line of every node in it.

    Attributes
    ----------
    file : str
        The path as given by the user (used verbatim in messages).
    data : object
        dict / list / scalars, as ``yaml.safe_load`` would give.
    lines : dict
        1-based line of each node, keyed by its field path tuple.
    """

    file: str
    data: object
    lines: dict = field(default_factory=dict)
    #: Field paths whose line is in another file (a URDF the spec takes its mechanism
    #: from) -> that file's path.
    files: dict = field(default_factory=dict)

    def line(self, path: Path_) -> int | None:
        """Line of ``path``, or of its nearest ancestor that has one."""
        return self.where(path)[1]

    def where(self, path: Path_) -> tuple:
        """(file, line) of ``path``, or of its nearest ancestor that has a line."""
        path = tuple(path)
        while path:
            if path in self.lines:
                return self.files.get(path, self.file), self.lines[path]
            path = path[:-1]
        return self.file, self.lines.get((), None)

    def splice(self, file: str, lines: dict) -> None:
        """Take the lines of another file's fields (those this document has no line for)."""
        for path, line in lines.items():
            if path not in self.lines:
                self.lines[path] = line
                self.files[path] = file


class SpecLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with the YAML 1.2 core schema's plain scalars.

    PyYAML resolves plain scalars by YAML 1.1, whose rules silently change what a spec
    says: ``gear: 50:1`` is the base-60 number 3001, ``gear: 050`` the octal 40, a step at
    ``1:30`` s is 90 s, and ``parent: no`` or a body named ``on`` is a bool. YAML 1.2
    (and so JSON) reads only ``true``/``false`` as bools and decimal digits as integers;
    ``1e-3`` is a float (YAML 1.1 wants ``1.0e-3``); dates stay text. Anything else is
    text, which a numeric field then refuses with its line.
    """


SpecLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers
            if tag not in ("tag:yaml.org,2002:bool", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
                           "tag:yaml.org,2002:timestamp")]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
SpecLoader.add_implicit_resolver("tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                                 list("tTfF"))
SpecLoader.add_implicit_resolver("tag:yaml.org,2002:int", re.compile(r"^[-+]?[0-9]+$"), list("-+0123456789"))
SpecLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
               r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+.0123456789"))


def _decimal_int(loader, node):
    """An integer in decimal, as YAML 1.2 reads it (``050`` is 50, not octal 40)."""
    text = loader.construct_scalar(node)
    try:
        return int(text, 10)
    except ValueError:  # an explicit !!int tag on something else
        raise yaml.constructor.ConstructorError(None, None, f"'{text}' is not a decimal integer",
                                                node.start_mark) from None


SpecLoader.add_constructor("tag:yaml.org,2002:int", _decimal_int)

#: The scalar tags a spec may write explicitly (``!!float 5``); every other tag (``!!binary``,
#: ``!!timestamp``, ``!!python/...``) is refused with its line.
SCALAR_TAGS = {"tag:yaml.org,2002:str": "text", "tag:yaml.org,2002:int": "an integer",
               "tag:yaml.org,2002:float": "a number", "tag:yaml.org,2002:bool": "true or false",
               "tag:yaml.org,2002:null": "null"}
#: Largest spec, task or catalogue file read [bytes]. The largest shipped spec is ~12 kB; a
#: long measured input belongs in a CSV table file (``type: table, csv: ...``), which has a
#: limit of its own. Parsing is ~7 us per byte in PyYAML, so a file at the limit loads in
#: seconds, not minutes.
MAX_FILE_BYTES = 2 * 2**20
#: Characters YAML takes as line breaks that editors and grep show as none: a key after
#: one would be read as a line of its own ('# old: qd0 was<U+2028>qd0: 5' sets qd0).
HIDDEN_LINE_BREAKS = {"\u0085": "NEXT LINE (U+0085)", "\u2028": "LINE SEPARATOR (U+2028)",
                      "\u2029": "PARAGRAPH SEPARATOR (U+2029)"}

_PLAIN_TAGS = {yaml.MappingNode: "tag:yaml.org,2002:map", yaml.SequenceNode: "tag:yaml.org,2002:seq"}
#: Most values a document may expand to, each use of an alias counted anew. Aliases are
#: expanded where they are used, so a few hundred bytes of nested aliases can stand for
#: billions of values (a "billion laughs"). The cap is far above what a spec holds, even
#: one with an inline table of 100 000 points (200 000 values; a measured input belongs in
#: a CSV file anyway). (benchmarks/README.md, "Design measurements: Spec sizes")
MAX_NODES = 1_000_000


class _Expansion:
    """What a conversion has expanded so far: the node count, and the collection nodes on
    the path from the root (an alias back to one of them is a cycle)."""

    def __init__(self):
        self.count = 0
        self.open: set = set()


def _convert(node, loader, path, lines, issues, file, seen=None):
    seen = _Expansion() if seen is None else seen
    seen.count += 1
    if seen.count > MAX_NODES:
        raise SpecError([SpecIssue(file, node.start_mark.line + 1, ".".join(map(str, path)) or "<root>",
                                   f"the document has more than {MAX_NODES} values, each use of an alias "
                                   f"counted; a spec is far smaller (aliases nested in aliases expand to "
                                   f"more than they look; a long table belongs in a CSV file)")])
    if id(node) in seen.open:
        issues.append(SpecIssue(file, node.start_mark.line + 1, ".".join(map(str, path)) or "<root>",
                                "this alias refers to a value that contains it (a cycle)"))
        return None
    lines[path] = node.start_mark.line + 1
    expected = _PLAIN_TAGS.get(type(node))
    if expected is not None and node.tag != expected:
        # only plain mappings and lists: a tag such as !!python/object is never honoured
        issues.append(SpecIssue(file, node.start_mark.line + 1, ".".join(map(str, path)) or "<root>",
                                f"unsupported YAML tag '{node.tag}'"))
        return None
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        seen.open.add(id(node))
        try:
            return _convert_collection(node, loader, path, lines, issues, file, seen)
        finally:
            seen.open.discard(id(node))
    return _scalar(node, loader, path, issues, file)


def _scalar(node, loader, path, issues, file):
    """A scalar node's value; a tag the spec language does not take, or text its tag cannot
    read (``!!float fifty``, ``!!bool maybe``), is an issue at its line, not a traceback."""
    where = (file, node.start_mark.line + 1, ".".join(map(str, path)) or "<root>")
    if node.tag not in SCALAR_TAGS:
        issues.append(SpecIssue(*where, f"unsupported YAML tag '{node.tag}'; a value is written plain "
                                f"(a number, text, true/false)"))
        return None
    try:
        value = loader.construct_object(node, deep=True)
    except (yaml.YAMLError, ValueError, TypeError, IndexError, KeyError, AttributeError, OverflowError):
        issues.append(SpecIssue(*where, f"'{str(node.value)[:40]}' cannot be read as {SCALAR_TAGS[node.tag]} "
                                f"(its tag {node.tag.rsplit(':', 1)[-1]!r} says it is one)"))
        return None
    if isinstance(value, float) and not math.isfinite(value) and node.style is None and node.tag.endswith("float") \
            and node.value.lstrip("+-").lower() not in (".inf", ".nan"):
        issues.append(SpecIssue(*where, f"'{node.value[:40]}' is beyond the range of numbers"))
        return None
    return value


def _convert_collection(node, loader, path, lines, issues, file, seen):
    if isinstance(node, yaml.MappingNode):
        out = {}
        for key_node, value_node in node.value:
            key = loader.construct_object(key_node, deep=True)
            if not isinstance(key, (str, int)) or isinstance(key, bool):
                issues.append(SpecIssue(file, key_node.start_mark.line + 1, ".".join(map(str, path)) or "<root>",
                                        f"mapping key {key!r} must be a name"))
                continue
            key = str(key)
            if key in out:
                issues.append(SpecIssue(file, key_node.start_mark.line + 1, ".".join(map(str, path + (key,))),
                                        f"duplicate key '{key}' (first at line {lines[path + (key,)]})"))
                continue
            lines[path + (key,)] = key_node.start_mark.line + 1
            out[key] = _convert(value_node, loader, path + (key,), lines, issues, file, seen)
            # a key's own line is the more useful one for a mapping or list value
            lines[path + (key,)] = key_node.start_mark.line + 1
        return out
    return [_convert(item, loader, path + (i,), lines, issues, file, seen) for i, item in enumerate(node.value)]


def read_regular_file(file: str, limit: int, *, field: str, what: str, too_large: str) -> bytes:
    """The bytes of ``file``, a regular file of at most ``limit`` bytes.

    Opened without blocking: opening a FIFO for reading would wait for a writer. A device
    (/dev/zero), a FIFO or a folder has no end to read and is refused.

    Raises
    ------
    SpecError
        Naming ``file`` and ``field``: unreadable, not a regular file, or larger than
        ``limit`` (the message ``too_large``); ``what`` names what was expected.
    """
    try:
        fd = os.open(file, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise SpecError([SpecIssue(file, None, field, f"not a regular file (a device, a pipe or a folder?); "
                                           f"give the path of {what}")])
            data = fh.read(limit + 1)
    except OSError as exc:
        raise SpecError([SpecIssue(file, None, field, f"cannot read: {exc.strerror}")]) from None
    if len(data) > limit:
        raise SpecError([SpecIssue(file, None, field, too_large)])
    return data


def load_document(path: str | Path) -> Document:
    """Read and safely parse one YAML file.

    Raises
    ------
    SpecError
        The file is missing, is not valid YAML, or repeats a key.
    """
    file = str(path)
    data = read_regular_file(file, MAX_FILE_BYTES, field="<file>", what="a YAML file",
                             too_large=f"larger than {MAX_FILE_BYTES // 2**20} MiB; a spec is far smaller (a long "
                                       f"table of times and values belongs in a CSV file: type: table, csv: <file>)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        newline = b"\n"
        line = data.count(newline, 0, exc.start) + 1
        column = exc.start - data.rfind(newline, 0, exc.start)
        raise SpecError([SpecIssue(file, line, "<file>", f"not UTF-8 text: byte 0x{data[exc.start]:02x} at "
                                   f"column {column} (save the file as UTF-8)")]) from None
    return parse_document(text, file)


_KEY_LINE = re.compile(r"^( *)(- +)?([A-Za-z_][\w.-]*)\s*:(\s|$)")


def _field_at(text: str, line_index: int) -> str:
    """The dotted path of the block-mapping key on or above ``line_index`` (0-based), from
    the indentation of the text: for a syntax error, where no parsed nodes exist yet.
    ``<yaml>`` when no key precedes it."""
    stack: list = []
    for raw in text.splitlines()[: line_index + 1]:
        m = _KEY_LINE.match(raw)
        if not m:
            continue
        indent = len(m.group(1)) + len(m.group(2) or "")
        while stack and stack[-1][0] >= indent:
            stack.pop()
        stack.append((indent, m.group(3)))
    return ".".join(key for _, key in stack) or "<yaml>"


def parse_document(text: str, file: str = "<string>") -> Document:
    """Parse YAML text (see :func:`load_document`)."""
    issues: list[SpecIssue] = []
    hidden = [(i, c) for i, c in enumerate(text) if c in HIDDEN_LINE_BREAKS]
    if hidden:  # refused, not read: what a reader sees as one line would be two
        for i, c in hidden[:20]:
            line = text.count("\n", 0, i) + 1
            column = i - (text.rfind("\n", 0, i) + 1) + 1
            issues.append(SpecIssue(file, line, _field_at(text, line - 1),
                                    f"character {HIDDEN_LINE_BREAKS[c]} at column {column}: YAML reads it as a line "
                                    f"break, editors show none; replace it by a newline or delete it"))
        raise SpecError(issues)
    try:
        loader = SpecLoader(text)  # checks the characters: a NUL or other control byte
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        raise SpecError([SpecIssue(file, line, _field_at(text, line - 1),
                                   f"invalid YAML: character #x{exc.character:04x} is not allowed in YAML "
                                   f"text")]) from None
    try:
        node = loader.get_single_node()
        lines: dict = {}
        data = {} if node is None else _convert(node, loader, (), lines, issues, file)
    except yaml.MarkedYAMLError as exc:
        # the construct that is broken starts at the context mark (an unclosed '[' on the
        # line before the parser notices); without one, the problem mark is the place
        start = exc.context_mark if exc.context_mark is not None else exc.problem_mark
        line = start.line + 1 if start is not None else None
        message = f"invalid YAML: {exc.problem or exc}"
        if exc.context and exc.problem_mark is not None and start is not exc.problem_mark:
            message += f" on line {exc.problem_mark.line + 1} ({exc.context} that starts on this line)"
        field = _field_at(text, start.line) if start is not None else "<yaml>"
        raise SpecError([SpecIssue(file, line, field, message)]) from None
    except yaml.YAMLError as exc:
        raise SpecError([SpecIssue(file, None, "<yaml>", f"invalid YAML: {exc}")]) from None
    except RecursionError:  # PyYAML's parser and composer recurse once per nesting level
        raise SpecError([SpecIssue(file, None, "<yaml>", "invalid YAML: lists or mappings nested too deeply "
                                   "(hundreds of levels) for the parser; a spec needs a few")]) from None
    finally:
        loader.dispose()
    if issues:
        raise SpecError(issues)
    return Document(file, data, lines)
