"""Argument types of the ``emdyn`` command line: bad values fail at parse time.

Each function takes the argument's text and returns its value or raises
``argparse.ArgumentTypeError``, which argparse reports as ``emdyn <command>: error:
argument --dt: ...`` with exit status 2, before a spec is loaded or a model compiled (a
long simulation must not run only to fail on an unwritable ``--out``).
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path


def positive_number(text: str) -> float:
    """A finite number > 0 (times [s], tolerances)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got '{text}'")
    return value


def positive_integer(text: str) -> int:
    """An integer >= 1 (counts)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got '{text}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got '{text}'")
    return value


def file_to_write(text: str) -> str:
    """A file path whose folder exists and which is not itself a folder."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"'{text}' is a folder; give a file name")
    folder = path.parent
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write '{text}': folder '{folder}' does not exist")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise argparse.ArgumentTypeError(f"cannot write '{text}' (permission denied)")
    return text


#: The file types ``emdyn simulate --out`` writes: CSV, or numpy's npz (Result.to_npz).
RESULT_SUFFIXES = (".csv", ".txt", ".npz", "")


def result_to_write(text: str) -> str:
    """A file to write (see :func:`file_to_write`) that is a CSV or an ``.npz``: any other
    suffix would get CSV text under a name that says otherwise."""
    file_to_write(text)
    if Path(text).suffix.lower() not in RESULT_SUFFIXES:
        raise argparse.ArgumentTypeError(f"cannot write a result as '{text}': the file name must end in .csv or "
                                         f".npz (or .txt, or no suffix, for CSV)")
    return text


def figure_to_write(text: str) -> str:
    """A file to write (see :func:`file_to_write`) in a format matplotlib can save."""
    file_to_write(text)
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    suffix = Path(text).suffix.lower().lstrip(".")
    if suffix not in formats:
        raise argparse.ArgumentTypeError(f"cannot save a figure as '{text}': the file name must end in one of "
                                         f"{', '.join('.' + f for f in sorted(formats))}")
    return text


def animation_to_write(text: str) -> str:
    """A file to write (see :func:`file_to_write`) named ``.gif`` or ``.mp4``."""
    file_to_write(text)
    from emdyn.viz.options import FORMATS

    if Path(text).suffix.lower() not in FORMATS:
        raise argparse.ArgumentTypeError(f"cannot write an animation as '{text}': the file name must end in "
                                         f"{' or '.join(FORMATS)}")
    return text


def folder_to_write(text: str) -> str:
    """A folder that exists, or that can be made (with its missing parents) under the
    nearest folder that exists; either must be writable."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"'{text}' exists and is not a folder")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise argparse.ArgumentTypeError(f"cannot make folder '{text}': '{existing}' is not a folder")
    if not os.access(existing, os.W_OK):
        raise argparse.ArgumentTypeError(f"cannot write into '{existing}' (permission denied)")
    return text
