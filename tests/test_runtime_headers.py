"""The Python side of every C struct, enum and shared constant is read from the runtime's
headers (emdyn.runtime.headers): checked here member by member against what the C
compiler makes of the same headers.

A C program generated from the parsed declarations prints ``sizeof`` and every member's
``offsetof``, every enum member and every numeric ``#define``; the ctypes structures the
binding uses must agree with all of it. The same check against a header with two members
swapped shows that it catches a mirror out of step with its header.
"""

from __future__ import annotations

import ctypes
import re
import subprocess

import pytest

from emdyn.codegen.c_text import initializer
from emdyn.runtime import binding
from emdyn.runtime.headers import PUBLIC_HEADERS, Declarations, HeaderError, header_text, runtime_declarations

from conftest import ROOT

RUNTIME = ROOT / "emdyn" / "runtime"


def _c_layout(decls: Declarations, include_dir, tmp_path) -> dict:
    """{(struct, member): offset}, {struct: size}, {constant: value} as the C compiler has
    them, for every declaration in ``decls``."""
    lines = ["#include <stdio.h>", "#include <stddef.h>", *(f'#include "{h}"' for h in PUBLIC_HEADERS),
             "int main(void)", "{"]
    for s in decls.structs.values():
        lines.append(f'    printf("size {s.name} %zu\\n", sizeof({s.name}));')
        for f in s.fields:
            lines.append(f'    printf("offset {s.name} {f.name} %zu\\n", offsetof({s.name}, {f.name}));')
    for name, value in decls.constants.items():
        fmt = "%.17g" if isinstance(value, float) else "%lld"
        cast = "(double)" if isinstance(value, float) else "(long long)"
        lines.append(f'    printf("constant {name} {fmt}\\n", {cast}({name}));')
    lines += ["    return 0;", "}"]
    (tmp_path / "layout.c").write_text("\n".join(lines) + "\n")
    exe = tmp_path / "layout"
    subprocess.run(["cc", "-std=c99", "-Wall", "-Werror", f"-I{include_dir}", str(tmp_path / "layout.c"), "-o",
                    str(exe)], check=True, capture_output=True, text=True)
    offsets, sizes, constants = {}, {}, {}
    for line in subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.splitlines():
        kind, *rest = line.split()
        if kind == "size":
            sizes[rest[0]] = int(rest[1])
        elif kind == "offset":
            offsets[rest[0], rest[1]] = int(rest[2])
        else:
            constants[rest[0]] = float(rest[1])
    return offsets, sizes, constants


def _differences(decls: Declarations, c_offsets, c_sizes) -> list:
    """Members whose ctypes offset (built from ``decls``) differs from the C compiler's."""
    found = []
    for s in decls.structs.values():
        cls = decls.ctypes_struct(s.name)
        if ctypes.sizeof(cls) != c_sizes[s.name]:
            found.append(f"sizeof({s.name}): ctypes {ctypes.sizeof(cls)}, C {c_sizes[s.name]}")
        for f in s.fields:
            mine = getattr(cls, f.name).offset
            if mine != c_offsets[s.name, f.name]:
                found.append(f"{s.name}.{f.name}: ctypes {mine}, C {c_offsets[s.name, f.name]}")
    return found


def test_every_struct_member_enum_and_constant_is_read_as_the_compiler_has_it(tmp_path):
    decls = runtime_declarations()
    assert {"bdf_options", "bdf_stats", "bdf_problem", "emdyn_hooks", "emdyn_signal", "emdyn_model",
            "emdyn_function", "rbd_model"} <= set(decls.structs)
    offsets, sizes, constants = _c_layout(decls, RUNTIME, tmp_path)
    assert _differences(decls, offsets, sizes) == []
    assert set(offsets) == {(s.name, f.name) for s in decls.structs.values() for f in s.fields}
    for name, value in decls.constants.items():
        assert constants[name] == value, name
    assert len(decls.enum("emdyn_opcode").members) == 29 and decls.constants["BDF_N_STATUS"] == 11


def test_a_header_with_two_members_swapped_is_caught(tmp_path):
    """bdf_options with h_init and h_max exchanged in the header: the C compiler moves
    them, a Python mirror read from the real header then differs member by member (what a
    hand-written mirror would silently do), and one read from the swapped header agrees."""
    swapped_dir = tmp_path / "swapped"
    swapped_dir.mkdir()
    for name in PUBLIC_HEADERS:
        (swapped_dir / name).write_text(header_text(name))
    bdf = (swapped_dir / "bdf.h").read_text()
    h_init = re.search(r"^\s*double h_init;.*$", bdf, re.M).group(0)
    h_max = re.search(r"^\s*double h_max;.*$", bdf, re.M).group(0)
    bdf = bdf.replace(h_init, "@@").replace(h_max, h_init).replace("@@", h_max)
    (swapped_dir / "bdf.h").write_text(bdf)
    offsets, sizes, _ = _c_layout(runtime_declarations(), swapped_dir, tmp_path)
    assert sorted(_differences(runtime_declarations(), offsets, sizes)) == [
        "bdf_options.h_init: ctypes 16, C 24", "bdf_options.h_max: ctypes 24, C 16"]
    reread = Declarations((name, (swapped_dir / name).read_text()) for name in PUBLIC_HEADERS)
    assert _differences(reread, offsets, sizes) == []
    assert reread.struct("bdf_options").names[2:4] == ("h_max", "h_init")


def test_status_names_and_messages_are_the_c_runtimes(compiled):
    """One list in bdf.h (BDF_STATUS_LIST) makes the enum, the C tables and the binding's
    names: the compiled library names each status as the binding does."""
    lib = compiled("pendulum")._lib.lib
    lib.bdf_status_name.restype = lib.bdf_status_message.restype = ctypes.c_char_p
    lib.bdf_status_name.argtypes = lib.bdf_status_message.argtypes = [ctypes.c_int]
    for code, (name, message) in enumerate(zip(binding.STATUS_NAMES, binding.STATUS_MESSAGES)):
        assert lib.bdf_status_name(code).decode() == name
        assert lib.bdf_status_message(code).decode() == message
    assert binding.STATUS_NAMES[8] == "BDF_BAD_INPUT" and lib.bdf_status_name(11) == b"BDF_UNKNOWN"


def test_an_initialiser_must_name_every_member_and_only_members():
    """The descriptor emitters write designated initialisers checked against the header: a
    member the header gained (C would zero it silently) or lost fails at generation."""
    members = runtime_declarations().struct("emdyn_function").names
    assert initializer("emdyn_function", dict.fromkeys(members, "0")) == ".eval = 0, .work = 0, .sparsity_out = 0"
    with pytest.raises(ValueError, match=r"missing members \['sparsity_out'\], unknown members \[\]"):
        initializer("emdyn_function", {"eval": "0", "work": "0"})
    with pytest.raises(ValueError, match=r"unknown members \['jacobian'\]"):
        initializer("emdyn_function", {**dict.fromkeys(members, "0"), "jacobian": "0"})


def test_a_declaration_the_reader_does_not_know_is_an_error():
    with pytest.raises(HeaderError, match="struct s: 'int f\\(int\\)'"):
        Declarations([("x.h", "typedef struct { int f(int); } s;")])
    with pytest.raises(HeaderError, match="array length 'N' is no number or known constant"):
        Declarations([("x.h", "typedef struct { double a[N]; } s;")])
