"""Replace one marked section of ``benchmarks/README.md`` (shared by the benchmark scripts).

Every script owns the text between its ``<!-- <name>:start -->`` and ``<!-- <name>:end -->``
markers and leaves the rest of the file, which other scripts and people edit, untouched.
"""

from __future__ import annotations

from pathlib import Path

#: Header of a README created from scratch.
NEW_README = ("# Benchmarks\n\nResults of the scripts in this folder; each writes its own marked section. "
              "Compile flags of the generated code: [compile_flags.md](compile_flags.md).\n\n")


def markers(name: str) -> tuple[str, str]:
    """The start and end markers of section ``name``."""
    return f"<!-- {name}:start -->", f"<!-- {name}:end -->"


def write_section(path: Path, name: str, section: str) -> None:
    """Put ``section`` (which begins and ends with its own markers) in place of the marked
    section ``name`` of ``path``, re-read just now; append it when the markers are missing."""
    start_marker, end_marker = markers(name)
    if not (section.startswith(start_marker) and section.rstrip().endswith(end_marker)):
        raise ValueError(f"section text must be framed by the {name} markers")
    text = path.read_text() if path.exists() else NEW_README
    start, end = text.find(start_marker), text.find(end_marker)
    if start >= 0 and end > start:
        text = text[:start] + section.rstrip("\n") + text[end + len(end_marker):]
    else:
        text = text.rstrip("\n") + "\n\n" + section.rstrip("\n") + "\n"
    path.write_text(text)
