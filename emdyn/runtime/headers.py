"""The runtime's public C headers, read as data: the one description of every struct,
enum and constant that Python shares with the C.

The binding builds its ctypes structures and :mod:`struct` layouts from these
declarations, code generation checks its initialisers against them field by field, and
status names, signal opcodes and run defaults are the headers' own. So a field added,
removed or reordered in a header changes the Python side with it, and a Python constant
cannot drift from its C twin. (``tests/test_runtime_headers.py`` compiles every
declaration's ``offsetof`` and ``sizeof`` and compares them with what is read here.)

The reader understands the C the runtime's headers are written in, no more: object-like
``#define NAME number``, X-macro lists ``#define LIST(X) X(NAME, value, "text") ...`` (and
``LIST(MEMBER)`` inside an enum), ``enum`` and ``typedef enum`` with optional values, ``typedef
struct`` and ``struct`` with scalar, pointer, function-pointer, array and nested-struct
members (several declarators per line too), and scalar or function-pointer
``typedef``\\ s. Anything else in a struct body is an error, never a silent guess.
"""

from __future__ import annotations

import ctypes as C
import functools
import operator
import re
import struct
from dataclasses import dataclass
from importlib import resources

#: The headers the binding and code generation read, in include order.
PUBLIC_HEADERS = ("signals.h", "rbd.h", "emdyn_model.h", "bdf.h", "simulate.h")

#: C scalar types (after dropping const/volatile), their ctypes types and whether they are
#: floating point.
_SCALARS = {
    "double": (C.c_double, True), "float": (C.c_float, True), "int": (C.c_int, False), "long": (C.c_long, False),
    "long int": (C.c_long, False), "long long": (C.c_longlong, False), "long long int": (C.c_longlong, False),
    "size_t": (C.c_size_t, False), "char": (C.c_char, False), "unsigned int": (C.c_uint, False),
}
_POINTER = (C.c_void_p, False)
#: :mod:`struct` codes of standard size (``=``: native byte order, no implicit padding) by
#: byte count: integers (pointers are unsigned), floating point.
_INTEGER_CODES = {1: "b", 2: "h", 4: "i", 8: "q"}
_UNSIGNED_CODES = {4: "I", 8: "Q"}
_FLOAT_CODES = {4: "f", 8: "d"}
_QUALIFIERS = {"const", "volatile"}


class HeaderError(Exception):
    """A header holds a declaration this reader does not understand."""


@dataclass(frozen=True)
class Field:
    """One struct member: name, C type text (``double``, ``emdyn_function``, ...), pointer
    depth (a function pointer counts as 1) and array length (0: no array)."""

    name: str
    ctype: str
    pointer: int = 0
    array: int = 0


@dataclass(frozen=True)
class Struct:
    name: str
    fields: tuple

    @property
    def names(self) -> tuple:
        return tuple(f.name for f in self.fields)


@dataclass(frozen=True)
class Enum:
    """An enum's members in declaration order, with their values."""

    name: str
    members: tuple  # of (name, int)

    @property
    def names(self) -> tuple:
        return tuple(n for n, _ in self.members)

    def value(self, name: str) -> int:
        return dict(self.members)[name]


def _strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", " ", text)


def _number(text: str):
    text = text.strip()
    while text.startswith("(") and text.endswith(")"):
        text = text[1:-1].strip()
    try:
        return int(text, 0)
    except ValueError:
        return float(text)


class Declarations:
    """Structs, enums, typedefs and numeric ``#define``\\ s of some headers."""

    def __init__(self, texts):
        self.structs: dict[str, Struct] = {}
        self.enums: dict[str, Enum] = {}
        self.constants: dict[str, float | int] = {}
        self.scalar_typedefs: dict[str, str] = {}
        self.function_pointers: set = set()
        self.lists: dict[str, tuple] = {}
        for name, text in texts:
            self._read(name, text)
        self._ctypes: dict = {}

    # -- reading ---------------------------------------------------------------
    def _read(self, header: str, text: str) -> None:
        text = _strip_comments(text).replace("\\\n", " ")  # comments, then continued lines joined
        for m in re.finditer(r"^\s*#\s*define\s+(\w+)\(X\)\s+(.*)$", text, re.M):
            self.lists[m.group(1)] = tuple(
                (name, int(value), message) for name, value, message in
                re.findall(r'X\(\s*(\w+)\s*,\s*(-?\d+)\s*,\s*"((?:[^"\\]|\\.)*)"\s*\)', m.group(2)))
        for m in re.finditer(r"^\s*#\s*define\s+(\w+)\s+([-+0-9.eExXa-fA-F()]+)\s*$", text, re.M):
            try:
                self.constants[m.group(1)] = _number(m.group(2))
            except ValueError:
                pass  # not a number (an expression of other macros): not shared with Python
        code = re.sub(r"^\s*#[^\n]*", "", text, flags=re.M)
        for name, entries in self.lists.items():  # LIST(MEMBER) in an enum: its entries' names and values
            members = "".join(f"{entry} = {value}, " for entry, value, _ in entries)
            code = re.sub(rf"\b{name}\s*\(\s*\w+\s*\)", members, code)
        for m in re.finditer(r"(typedef\s+)?(struct|enum)\s*(\w*)\s*\{([^{}]*)\}\s*(\w*)\s*;", code):
            typedef, kind, tag, body, alias = m.groups()
            name = alias if typedef else tag
            if kind == "enum":
                self._enum(name or f"<anonymous in {header}>", body)
            else:
                if not name:
                    raise HeaderError(f"{header}: a struct without a name")
                self.structs[name] = Struct(name, self._fields(header, name, body))
        for m in re.finditer(r"typedef\s+([\w\s\*]+?)\s*\(\s*\*\s*(\w+)\s*\)\s*\(", code):
            self.function_pointers.add(m.group(2))
        for m in re.finditer(r"typedef\s+([\w\s]+?)\s+(\w+)\s*;", code):
            base = " ".join(w for w in m.group(1).split() if w not in _QUALIFIERS)
            if base in _SCALARS:
                self.scalar_typedefs[m.group(2)] = base

    def _enum(self, name: str, body: str) -> None:
        members, value = [], -1
        for item in (i.strip() for i in body.split(",")):
            if not item:
                continue
            member, _, given = item.partition("=")
            value = _number(given) if given.strip() else value + 1
            members.append((member.strip(), int(value)))
            self.constants[member.strip()] = int(value)
        self.enums[name] = Enum(name, tuple(members))

    def _fields(self, header: str, struct_name: str, body: str) -> tuple:
        fields = []
        for decl in (d.strip() for d in body.split(";")):
            if not decl:
                continue
            where = f"{header}: struct {struct_name}: '{' '.join(decl.split())}'"
            fp = re.fullmatch(r"([\w\s\*]+?)\(\s*\*\s*(\w+)\s*\)\s*\(.*\)", decl, re.S)
            if fp:
                fields.append(Field(fp.group(2), "function", 1))
                continue
            if "(" in decl:
                raise HeaderError(f"{where}: not a member declaration this reader knows")
            parts = [p.strip() for p in decl.split(",")]
            first = re.findall(r"\w+|\*|\[[^\]]*\]", parts[0])
            words = [t for t in first if re.fullmatch(r"\w+", t)]
            if len(words) < 2:
                raise HeaderError(f"{where}: no type and name")
            name_at = max(i for i, t in enumerate(first) if re.fullmatch(r"\w+", t))
            base_end = next((i for i, t in enumerate(first) if t == "*"), name_at)
            base = " ".join(w for w in first[:base_end] if w not in _QUALIFIERS and w != "struct")
            declarators = [first[base_end:]] + [re.findall(r"\w+|\*|\[[^\]]*\]", p) for p in parts[1:]]
            for tokens in declarators:
                names = [t for t in tokens if re.fullmatch(r"\w+", t) and t not in _QUALIFIERS]
                if len(names) != 1:
                    raise HeaderError(f"{where}: cannot read the declarator {' '.join(tokens)!r}")
                arrays = [t[1:-1] for t in tokens if t.startswith("[")]
                length = 0
                if arrays:
                    length = self._array_length(arrays[0], where)
                fields.append(Field(names[0], base, tokens.count("*"), length))
        return tuple(fields)

    def _array_length(self, text: str, where: str) -> int:
        text = text.strip()
        if text in self.constants:
            return int(self.constants[text])
        try:
            return int(text, 0)
        except ValueError:
            raise HeaderError(f"{where}: array length {text!r} is no number or known constant") from None

    # -- what Python builds from it -----------------------------------------------
    def struct(self, name: str) -> Struct:
        try:
            return self.structs[name]
        except KeyError:
            raise HeaderError(f"no struct {name!r} in {PUBLIC_HEADERS}; known: {sorted(self.structs)}") from None

    def x_list(self, name: str) -> tuple:
        """The entries ``(NAME, value, text)`` of the X-macro list ``name``."""
        try:
            return self.lists[name]
        except KeyError:
            raise HeaderError(f"no X-macro list {name!r} in {PUBLIC_HEADERS}; known: {sorted(self.lists)}") from None

    def enum(self, name: str) -> Enum:
        try:
            return self.enums[name]
        except KeyError:
            raise HeaderError(f"no enum {name!r} in {PUBLIC_HEADERS}; known: {sorted(self.enums)}") from None

    def _scalar(self, field: Field):
        if field.pointer or field.ctype == "function" or field.ctype in self.function_pointers:
            return _POINTER
        base = self.scalar_typedefs.get(field.ctype, field.ctype)
        if base in _SCALARS:
            return _SCALARS[base]
        return None

    def ctypes_struct(self, name: str):
        """A ``ctypes.Structure`` with the struct's members in order: scalars as their
        ctypes types, every pointer (function pointers too) as ``c_void_p`` (the binding
        passes addresses), nested structs by value."""
        if name in self._ctypes:
            return self._ctypes[name]
        members = []
        for f in self.struct(name).fields:
            scalar = self._scalar(f)
            if scalar is not None:
                ctype = scalar[0]
            elif f.ctype in self.structs:
                ctype = self.ctypes_struct(f.ctype)
            else:
                raise HeaderError(f"struct {name}: member {f.name} has the unknown type {f.ctype!r}")
            members.append((f.name, ctype * f.array if f.array else ctype))
        cls = type(name, (C.Structure,), {"_fields_": members, "__doc__": f"ctypes mirror of {name} (read from "
                                                                          f"the runtime's headers)."})
        self._ctypes[name] = cls
        return cls

    def layout(self, name: str) -> Layout:
        """The :class:`Layout` of a struct of scalars and pointers, for packing it in one call."""
        return Layout(self, name)


class Layout:
    """A flat struct's byte layout for :mod:`struct`, with explicit padding taken from the
    ctypes structure (so from the header), and packing by member name."""

    def __init__(self, decls: Declarations, name: str):
        cls = decls.ctypes_struct(name)
        fmt, at = ["="], 0
        for f in decls.struct(name).fields:
            scalar = decls._scalar(f)
            if scalar is None or f.array:
                raise HeaderError(f"struct {name}: member {f.name} is not a scalar or a pointer")
            offset, size = getattr(cls, f.name).offset, C.sizeof(scalar[0])
            codes = _FLOAT_CODES if scalar[1] else (_UNSIGNED_CODES if scalar is _POINTER else _INTEGER_CODES)
            fmt += ["x"] * (offset - at) + [codes[size]]
            at = offset + size
        fmt += ["x"] * (C.sizeof(cls) - at)
        self.name = name
        self.names = decls.struct(name).names
        self.struct = struct.Struct("".join(fmt))
        if self.struct.size != C.sizeof(cls):
            raise HeaderError(f"struct {name}: layout of {self.struct.size} bytes, ctypes says {C.sizeof(cls)}")
        self._order = operator.itemgetter(*self.names)

    def pack_into(self, buffer, values: dict) -> None:
        """Write ``values`` ({member: value}, every member) into ``buffer`` in one call."""
        self.struct.pack_into(buffer, 0, *self._order(values))

    def unpack(self, buffer) -> dict:
        return dict(zip(self.names, self.struct.unpack_from(buffer)))


def header_text(name: str) -> str:
    """The text of one of the runtime's files (package data of :mod:`emdyn.runtime`)."""
    return resources.files(__package__).joinpath(name).read_text(encoding="utf-8")


@functools.lru_cache(maxsize=1)
def runtime_declarations() -> Declarations:
    """The declarations of :data:`PUBLIC_HEADERS` (read once per process)."""
    return Declarations((name, header_text(name)) for name in PUBLIC_HEADERS)
