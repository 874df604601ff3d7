"""The ``emdyn`` command line: a thin layer over the functions a user calls from Python."""

from __future__ import annotations

import argparse
import sys

from emdyn.errors import EmdynError, SpecError


def _cmd_check(args) -> int:
    import emdyn
    from emdyn.summary import describe

    model = emdyn.load(args.spec, mode=args.mode)
    print(describe(model))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="emdyn", description="Electromechanical simulation of "
                                     "mechanisms driven by DC motors.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("check", help="validate a spec and print a summary")
    p.add_argument("spec", help="YAML spec file")
    p.add_argument("--mode", choices=("motor", "ideal"), help="override the spec's mode")
    p.set_defaults(func=_cmd_check)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``emdyn`` command; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except SpecError as exc:
        print(f"emdyn: {exc}", file=sys.stderr)
        return 2
    except EmdynError as exc:
        print(f"emdyn: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
