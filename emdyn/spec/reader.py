"""Typed, located access to a parsed YAML document, collecting every problem.

The loader asks a :class:`Reader` for fields by path; each failed check records a
:class:`~emdyn.errors.SpecIssue` with file, line and field path and returns ``None``, so
one pass reports every problem at once instead of stopping at the first.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from pathlib import Path

from emdyn.errors import SpecIssue
from emdyn.spec import units
from emdyn.spec.limits import MAX_MAGNITUDE
from emdyn.spec.yaml_source import Document

MISSING = object()
#: difflib similarity above which a name is suggested (0.5 lets 'j2' suggest 'j1').
SUGGESTION_CUTOFF = 0.5


def field_name(path) -> str:
    """Dotted display form of a field path: ``motors.m1.input.levels[2]``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "<root>"


def suggestion(name: str, valid) -> str:
    """`` (did you mean 'x'?)`` for the nearest valid name, and the valid names."""
    valid = sorted({str(v) for v in valid})  # a key may be both required and optional
    close = difflib.get_close_matches(str(name), valid, n=1, cutoff=SUGGESTION_CUTOFF)
    shown = ", ".join(valid[:12]) + (", ..." if len(valid) > 12 else "")
    if close:
        return f"; did you mean '{close[0]}'? Valid: [{shown}]"
    return f"; valid: [{shown}]" if valid else ""


class Reader:
    """Field access with checks over one :class:`Document`.

    Attributes
    ----------
    issues : list of SpecIssue
    defaults : list of str
        Field paths filled from documented defaults, in order.
    warnings : list of str
    """

    def __init__(self, doc: Document):
        self.doc = doc
        self.issues: list[SpecIssue] = []
        self.defaults: list[str] = []
        self.warnings: list[str] = []

    # -- reporting ---------------------------------------------------------
    def error(self, path, message: str) -> None:
        file, line = self.doc.where(path)
        self.issues.append(SpecIssue(file, line, field_name(path), message))

    def warn(self, path, message: str) -> None:
        file, line = self.doc.where(path)
        where = f"{file}:{line}" if line else file
        self.warnings.append(f"{where}: {field_name(path)}: {message}")

    # -- structure ---------------------------------------------------------
    def mapping(self, path, value, required=(), optional=()) -> dict | None:
        """Check ``value`` is a mapping with only known keys and all required ones."""
        if not isinstance(value, dict):
            self.error(path, f"expected a mapping, got {_kind(value)}")
            return None
        allowed = tuple(required) + tuple(optional)
        meant = set()  # required keys an unknown one is the misspelling of: said once, there
        for key in value:
            if key not in allowed:
                self.error(tuple(path) + (key,), f"unknown field '{key}'{suggestion(key, allowed)}")
                meant.update(difflib.get_close_matches(str(key), [str(k) for k in allowed], n=1,
                                                       cutoff=SUGGESTION_CUTOFF))
        for key in required:
            if key not in value and key not in meant:
                self.error(path, f"missing required field '{key}'")
        return value

    def named_mappings(self, path, value) -> dict:
        """A mapping of name -> mapping (bodies, joints, motors); names must be element
        names (:func:`is_element_name`)."""
        if value is MISSING or value is None:
            return {}
        if not isinstance(value, dict):
            self.error(path, f"expected a mapping of names to entries, got {_kind(value)}")
            return {}
        for name in value:
            if not is_element_name(name):
                self.error(tuple(path) + (name,), f"name {name!r} {ELEMENT_NAME_RULE}")
        return value

    # -- scalars -----------------------------------------------------------
    def quantity(self, path, value, dim, *, default=MISSING, positive=False,
                 nonnegative=False, nonzero=False):
        """A scalar quantity converted to SI, with optional sign checks.

        A missing value takes ``default`` (recorded in :attr:`defaults`) or is an error.
        """
        if value is MISSING:
            if default is MISSING:
                self.error(path, f"missing required {dim.name} [{dim.si}]")
                return None
            self.defaults.append(f"{field_name(path)} = {float(default):g} {dim.si}")
            return float(default)
        try:
            x = units.to_si(value, dim)
        except units.UnitError as exc:
            self.error(path, str(exc))
            return None
        if not math.isfinite(x):
            self.error(path, f"must be finite, got {value!r}")
            return None
        if abs(x) > MAX_MAGNITUDE:
            unit = "" if dim.si in ("1", "dimensionless") else f" {dim.si}"
            self.error(path, f"{value!r} is beyond any mechanism (|value| <= {MAX_MAGNITUDE:g}{unit})")
            return None
        # a value that fails its sign check is not returned: later stages would divide by it
        if positive and not x > 0:
            self.error(path, f"must be > 0, got {value!r}")
            return None
        if nonnegative and x < 0:
            self.error(path, f"must be >= 0, got {value!r}")
            return None
        if nonzero and x == 0:
            self.error(path, "must be non-zero")
            return None
        return x

    def vector(self, path, value, dim, n=3, *, default=MISSING, derived=False):
        """A list of ``n`` quantities, each converted to SI.

        A missing value takes ``default``; it is recorded in :attr:`defaults` unless
        ``derived`` (computed from other fields, e.g. a shape's centre of mass).
        """
        if value is MISSING:
            if default is MISSING:
                self.error(path, f"missing required {n}-vector of {dim.name} [{dim.si}]")
                return None
            if not derived:
                self.defaults.append(f"{field_name(path)} = [{', '.join(f'{float(v):g}' for v in default)}] {dim.si}")
            return tuple(float(v) for v in default)
        if not isinstance(value, list) or len(value) != n:
            self.error(path, f"expected a list of {n} values ({dim.name} [{dim.si}]), got {_kind(value)}")
            return None
        out = [self.quantity(tuple(path) + (i,), v, dim) for i, v in enumerate(value)]
        return None if any(v is None for v in out) else tuple(out)

    def number_list(self, path, value, dim, *, min_len=1):
        if not isinstance(value, list) or len(value) < min_len:
            self.error(path, f"expected a list of at least {min_len} {dim.name} values, got {_kind(value)}")
            return None
        out = [self.quantity(tuple(path) + (i,), v, dim) for i, v in enumerate(value)]
        return None if any(v is None for v in out) else tuple(out)

    def choice(self, path, value, options, *, default=MISSING, reported=False):
        """One of ``options``; ``reported``: a missing value was already reported."""
        if value is MISSING:
            if reported:
                return None
            if default is MISSING:
                self.error(path, f"missing required field; one of {list(options)}")
                return None
            return default
        if value not in options:
            self.error(path, f"'{value}' is not valid{suggestion(value, options)}")
            return None
        return value

    def boolean(self, path, value, *, default=False):
        if value is MISSING:
            return default
        if not isinstance(value, bool):
            self.error(path, f"expected true or false, got {value!r}")
            return default
        return value

    def string(self, path, value, *, default=MISSING):
        if value is MISSING:
            if default is MISSING:
                self.error(path, "missing required text")
                return None
            return default
        if not isinstance(value, str):
            self.error(path, f"expected text, got {_kind(value)}")
            return None
        return value

    def local_file(self, path, value, what: str):
        """The file ``value`` names, relative to the folder of the document (or absolute).

        A relative path must stay inside that folder (``../`` out of it is refused, as a
        catalogue entry is a plain name): a spec or task handed on to others then names
        only its own files. Returns the path, or None with the issue recorded.
        """
        text = self.string(path, value)
        if text is None:
            return None
        if not text.strip() or "\x00" in text or len(text) > MAX_PATH_LENGTH:
            self.error(path, f"expected the path of {what} (at most {MAX_PATH_LENGTH} characters)")
            return None
        base = Path(os.path.abspath(Path(self.doc.file).parent))
        given = Path(text).expanduser()
        if given.is_absolute():
            return given
        resolved = Path(os.path.normpath(base / given))
        if resolved != base and base not in resolved.parents:
            self.error(path, f"'{text}' leaves the folder of {Path(self.doc.file).name}; name {what} inside it, "
                       f"or by an absolute path")
            return None
        return resolved

    def reference(self, path, value, valid, what: str):
        """A name that must be one of ``valid`` (a body, a joint, ...)."""
        if value is MISSING:
            self.error(path, f"missing required {what} name")
            return None
        if not isinstance(value, str) or value not in valid:
            self.error(path, f"unknown {what} '{value}'{suggestion(value, valid)}")
            return None
        return value


#: Longest file path a spec or task may give.
MAX_PATH_LENGTH = 1024


#: An element name (body, joint, marker, force element, motor): it prefixes signal names
#: ('<name>.q') and URDF names keep theirs, ROS namespaces and all ('arm/link_1.0').
_ELEMENT_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_./-]*")
ELEMENT_NAME_RULE = "must start with an ASCII letter or '_' and hold only ASCII letters, digits, '_', '-', '.' and '/'"
#: Longest element name.
MAX_ELEMENT_NAME = 128


def is_element_name(name) -> bool:
    """A name of a body, joint, marker, force element or motor (see ``_ELEMENT_NAME``)."""
    return isinstance(name, str) and len(name) <= MAX_ELEMENT_NAME and _ELEMENT_NAME.fullmatch(name) is not None


def is_identifier(name) -> bool:
    """A name of the spec language: an ASCII letter, then ASCII letters, digits and '_'."""
    return isinstance(name, str) and name[:1].isalpha() and all(c.isalnum() or c == "_" for c in name) \
        and name.isascii()


def _kind(value) -> str:
    if value is MISSING:
        return "nothing"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return f"{type(value).__name__} {value!r}"
