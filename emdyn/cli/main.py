"""The ``emdyn`` command line: a thin layer over the functions a user calls from Python.

Each command imports the stages it runs when it runs, so that ``emdyn --help`` and an
argument error cost no CasADi or matplotlib import.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from emdyn.cli.args import (
    animation_to_write,
    figure_to_write,
    folder_to_write,
    positive_integer,
    positive_number,
    result_to_write,
)
from emdyn.errors import ComparisonError, CompileError, EmdynError, SimulationError, SpecError
from emdyn.viz.options import UP_CHOICES

#: Exit status of ``emdyn optimize`` when IPOPT solved the task but the C re-simulation of
#: its inputs breaks a limit or strays from the optimizer's motion (1: an error; 2: a spec
#: or usage error).
VERIFICATION_FAILED = 3
#: ``emdyn modes`` at the spec's start notes that it is no equilibrium when some |x'| is
#: above this [SI units per second]: modes of a moving point hold only near that instant.
EQUILIBRIUM_RATE = 1e-9
#: Exit status after Ctrl-C (128 + SIGINT, as a shell reports it).
INTERRUPTED = 130


class UsageError(Exception):
    """A command-line value the spec refuses (``--set``): exit status 2, as argparse's."""


def folder_argument(text: str, what: str) -> str:
    """``text`` through :func:`folder_to_write`, its refusal a :class:`UsageError`."""
    try:
        return folder_to_write(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"{what}: {exc}") from None


def _cmd_check(args) -> int:
    from emdyn.model import load
    from emdyn.model.summary import describe

    model = load(args.spec, mode=args.mode)
    print(describe(model))
    return 0


def _cmd_import(args) -> int:
    from emdyn.files import write_text
    from emdyn.spec.urdf import read_urdf, spec_text

    robot = read_urdf(args.urdf, floating=args.floating, package_dirs=args.package_path or ())
    text = spec_text(robot)
    if args.output is None:
        sys.stdout.write(text)
        return 0
    write_text(args.output, text)
    print(f"wrote {args.output}: {len(robot.bodies)} bodies, {len(robot.joints)} joints, "
          f"{len(robot.dropped)} URDF elements not kept (listed at its top)")
    return 0


def _parse_sets(items, model):
    """``--set motors.m1.gear=150`` -> {name: SI value} (values may carry units)."""
    from emdyn.spec.units import DIMENSIONLESS, UnitError, dimension_of, to_si

    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"--set expects NAME=VALUE, got '{item}'")
        try:
            index = model.parameters.index(name.strip())
        except KeyError as exc:
            raise UsageError(f"--set {item}: {exc.args[0]}") from None
        full = model.parameters.names[index]
        if full in out:
            raise UsageError(f"--set {item}: {full} is set twice")
        unit = model.parameters.entries[index].unit
        dim = DIMENSIONLESS if unit == "SI" else dimension_of(unit)
        try:
            out[full] = model.parameters.check(index, to_si(value.strip(), dim))
        except (UnitError, ValueError) as exc:
            raise UsageError(f"--set {item}: {exc}") from None
    try:  # the checks of the values together (a body's mass and inertia tensor)
        model.parameter_vector(out)
    except ValueError as exc:
        raise UsageError(f"--set: {exc}") from None
    return out


def _cmd_simulate(args) -> int:
    from emdyn.model import load
    from emdyn.sim import compile

    model = load(args.spec, mode=args.mode)
    params = _parse_sets(args.set, model)
    sim = compile(model, rebuild=args.rebuild)
    try:
        budget = {} if args.max_steps is None else {"max_steps": args.max_steps}
        result = sim.simulate(args.t_end, args.dt, rtol=args.rtol, atol=args.atol, params=params, **budget)
    except SimulationError as exc:
        # the failure is said first: a partial result that cannot be written must not hide it
        print(f"emdyn: {exc}", file=sys.stderr)
        partial = exc.result
        if partial is not None and len(partial.t):
            for path in (p for p in (args.out, args.plot) if p):
                _write_result(partial, path, f"partial result (t = 0 .. {partial.t[-1]:g} s, the last output "
                              f"time reached)")
        return 1
    except KeyboardInterrupt:
        print("emdyn: interrupted (Ctrl-C); nothing written", file=sys.stderr)
        return INTERRUPTED
    except ValueError as exc:  # an argument simulate() refuses (too many output times for --dt)
        raise UsageError(str(exc)) from None
    s = result.solver.stats
    print(f"{model.name} ({model.spec.mode}): t = 0 .. {result.t[-1]:g} s, {s['steps']} steps, "
          f"{s['residual_evals']} residuals, {s['newton_evals']} Newton matrices, "
          f"{result.solver.total_seconds * 1e3:.3g} ms in C"
          f" ({'cache hit' if sim.build.cache_hit else f'compiled in {sim.build.compile_seconds:.2f} s'})")
    from emdyn.analysis.limits import limit_violations

    for violation in limit_violations(model, result):
        print(f"limit exceeded: {violation}")
    failed = [path for path in (args.out, args.plot) if path and not _write_result(result, path, "result")]
    return 1 if failed else 0


def _write_result(result, path: str, what: str) -> bool:
    """Write ``result`` to ``path``: a figure for --plot's suffixes, ``.npz`` (numpy), else
    CSV. Says what it wrote, or why it could not, on stderr; False if it could not, so that
    one failed file does not keep the other from being written."""
    suffix = Path(path).suffix.lower()
    try:
        if suffix == ".npz":
            result.to_npz(path)
        elif suffix in (".csv", ".txt", ""):
            result.to_csv(path)
        else:
            from emdyn.viz.results import plot_result

            plot_result(result, path=path)
    except OSError as exc:
        print(f"emdyn: could not write the {what} to {path}: {exc.strerror or exc}", file=sys.stderr)
        return False
    print(f"wrote {what} to {path}" if what != "result" else f"wrote {path}",
          file=sys.stderr if what != "result" else sys.stdout)
    return True


def _cmd_compile(args) -> int:
    from emdyn.codegen.emit import generate
    from emdyn.model import load
    from emdyn.sim import compile

    model = load(args.spec, mode=args.mode)
    try:
        sim = compile(model, rebuild=args.rebuild)
    except CompileError:
        if args.output:  # the C is wanted without a compiler too (to build on another machine)
            _write_generated(generate(model.dae), args.output)
        raise
    if args.output:
        _write_generated(sim.generated, args.output)
    how = "cache hit" if sim.build.cache_hit else f"compiled in {sim.build.compile_seconds:.2f} s"
    print(f"library {sim.build.path} ({how})")
    return 0


def _write_generated(generated, folder: str) -> None:
    """Write the generated C into ``folder``, and warn of files an earlier emdyn left there
    that this model no longer emits (`cc folder/*.c` would compile them too)."""
    from emdyn.codegen.emit import GENERATOR_RECORD, stale_files, write

    written = write(generated, folder)
    print(f"wrote {len(written)} changed file(s) of {len(generated.files) + 1} (the C and {GENERATOR_RECORD}) to "
          f"{folder}; its model descriptor is "
          f"{generated.descriptor} (-DEMDYN_MODEL={generated.descriptor} for the runtime's programs/main.c)")
    stale = stale_files(generated, folder)
    if stale:
        print(f"emdyn: warning: {folder} also holds {', '.join(p.name for p in stale)}, which this model no "
              f"longer emits: remove them before `cc {folder.rstrip('/')}/*.c ...`", file=sys.stderr)


def _cmd_compare(args) -> int:
    from emdyn.model import load
    from emdyn.studies.comparison import FILES, PREFIXES, compare, summary_text, write
    from emdyn.viz.compare import FIGURES, write_figures

    model = load(args.spec)
    # the default folder gets --out's checks before the two runs, not after them
    out = args.out or folder_argument(f"compare-{model.name}", "the default output folder")
    try:
        cmp = compare(model, t_end=args.t_end, dt=args.dt, params=_parse_sets(args.set, model), rtol=args.rtol,
                      atol=args.atol, rebuild=args.rebuild)
    except ComparisonError as exc:
        # no comparison without both runs; what was computed is written, not lost
        print(f"emdyn: {exc}\nemdyn: no comparison (summary, figures) written", file=sys.stderr)
        Path(out).mkdir(parents=True, exist_ok=True)
        written = []
        for run, res in exc.completed.items():
            name = f"{run}.csv"
            written += [name] if _write_result(res, str(Path(out) / name), f"completed {run} run") else []
        if exc.result is not None and len(exc.result.t):
            name = f"{exc.run}.partial.csv"
            written += [name] if _write_result(exc.result, str(Path(out) / name),
                                               f"partial {exc.run} run (t = 0 .. {exc.result.t[-1]:g} s)") else []
        ours = [f"{r}{end}" for r in PREFIXES for end in (".csv", ".partial.csv")]
        _warn_left_over(out, [*FILES.values(), *FIGURES.values(), *(n for n in ours if n not in written)])
        return 1
    except ValueError as exc:  # an argument simulate() refuses (too many output times for --dt)
        raise UsageError(str(exc)) from None
    paths = write(cmp, out) + write_figures(cmp, out)
    print(summary_text(cmp.summary))
    print(f"wrote {len(paths)} files to {out.rstrip('/')}/: " + ", ".join(p.name for p in paths))
    _warn_left_over(out, [f"{r}{end}" for r in PREFIXES for end in (".csv", ".partial.csv")])
    return 0


def _warn_left_over(folder: str, names) -> None:
    """Say which of ``names`` (files `emdyn compare` writes) ``folder`` holds from an
    earlier run: they are not of this one, and are left alone (never deleted)."""
    left = sorted(n for n in set(names) if (Path(folder) / n).exists())
    if left:
        print(f"emdyn: warning: {folder.rstrip('/')}/ also holds {', '.join(left)} from an earlier run, "
              f"not of this one", file=sys.stderr)


def _cmd_animate(args) -> int:
    from emdyn.model import load
    from emdyn.sim import compile
    from emdyn.viz.animation import animate, joint_positions_from_result, read_result

    model = load(args.spec)
    params = _parse_sets(args.set, model)
    if args.result:
        table = read_result(args.result)
        labels = ("motor", "ideal") if args.run == "both" else ((args.run,) if args.run else ("",))
        runs = {label: joint_positions_from_result(model, table, run=label) for label in labels}
    else:
        modes = ("motor", "ideal") if args.run == "both" else (args.run or model.spec.mode,)
        runs = {}
        for mode in modes:
            res = compile(model.with_mode(mode)).simulate(args.t_end, params=params)
            runs[mode if len(modes) > 1 else ""] = joint_positions_from_result(model.with_mode(mode), res)
    path = animate(model, runs, args.out, fps=args.fps, frames=args.frames, up=args.up, params=params)
    print(f"wrote {path}")
    return 0


def _cmd_optimize(args) -> int:
    from emdyn.optimization import optimize
    from emdyn.viz.plan import plot_plan

    plan = optimize(args.task)
    print(f"{plan.task.name}: T = {plan.T:.6g} s; {plan.report}")
    ver = plan.verify(folder=args.out)
    print(ver)
    if args.out:
        print(f"wrote the optimized inputs (CSV) and a spec snippet to {args.out.rstrip('/')}/: "
              + ", ".join(p.name for p in ver.files.values()))
    if args.plot:
        plot_plan(plan, ver, args.plot)
        print(f"wrote {args.plot}")
    if not ver.ok:  # the inputs and plot are written: a failed check loses nothing
        print(f"emdyn optimize: {plan.task.name}: the C re-simulation does not verify the plan: "
              + "; ".join(ver.problems), file=sys.stderr)
        return VERIFICATION_FAILED
    return 0


def _cmd_modes(args) -> int:
    import numpy as np

    from emdyn.analysis import equilibrium, linearize, modes
    from emdyn.model import load

    model = load(args.spec, mode=args.mode)
    params = _parse_sets(args.set, model)
    note = ""
    if args.at == "x0":  # the spec's consistent start, inputs at t = 0
        (x_op, xd_op), u_op = model.initial_state(params=params), None
        where = "the spec's start (inputs at t = 0)"
        k = int(np.argmax(np.abs(xd_op))) if len(xd_op) else 0
        if len(xd_op) and abs(xd_op[k]) > EQUILIBRIUM_RATE:
            note = (f"note: the start is not an equilibrium (der({model.state_names[k]}) = {xd_op[k]:.4g} "
                    f"{_rate_unit(model, k)}): these modes hold only near this instant; "
                    "`--at equilibrium` linearizes about a rest point")
    else:  # static equilibrium with zero driver inputs, Newton from the spec's start
        u_op = np.zeros(len(model.inputs))
        x_op = equilibrium(model, model.initial_state(params=params)[0], u_op, params=params)
        where = "a static equilibrium with zero inputs (Newton from the spec's start)"
    lm = linearize(model, x_op, u_op, params=params)
    modal = modes(lm)
    if args.at != "x0":
        unstable = [m for m in modal.modes if m.grows]
        if unstable:  # Newton finds rest points, stable or not (an inverted arm, a four-bar's toggle)
            worst = max(unstable, key=lambda m: m.eigenvalue.real)
            note = (f"note: this equilibrium is unstable: {len(unstable)} mode(s) grow, the fastest at "
                    f"Re(lambda) = {worst.eigenvalue.real:.4g} 1/s (Newton starts from the spec's q0: another q0 "
                    f"may reach another equilibrium)")
    mode = model.spec.mode if model.spec.motors else "no motors"
    print(f"{model.name} ({mode}): {lm.n_states} states at {where}; "
          f"{modal.n_zero_eigenvalues} zero eigenvalue(s), {len(modal.of_kind('rigid-body'))} rigid-body mode(s)")
    if note:
        print(note)
    print(modal.table(args.n))
    if args.plot:
        from emdyn.viz.modes import plot_mode_shapes

        plot_mode_shapes(modal, model, args.plot, n=args.n_plot)
        print(f"wrote {args.plot}")
    return 0


def _rate_unit(model, k: int) -> str:
    """Unit of der(state k): the state's unit per second."""
    from emdyn.sim.result import rate_unit

    name = model.state_names[k]
    return rate_unit(model.output_units[model.output_names.index(name)] if name in model.output_names else "")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="emdyn", description="Electromechanical simulation of "
                                     "mechanisms driven by DC motors.")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="also log emdyn's decisions to stderr: cache hits and misses, compiles, waits")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("check", help="validate a spec and print a summary")
    p.add_argument("spec", help="YAML spec file")
    p.add_argument("--mode", choices=("motor", "ideal"), help="override the spec's mode")
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser("import", help="write the emdyn spec (YAML) of a URDF robot, to edit and add motors to")
    p.add_argument("urdf", help="URDF file (xacro expanded)")
    p.add_argument("-o", "--output", help="the spec to write (replaced atomically); default: standard output")
    p.add_argument("--floating", action="store_true", help="the root link moves freely (a free joint)")
    p.add_argument("--package-path", action="append", metavar="DIR",
                   help="a folder package:// URIs resolve against (repeatable)")
    p.set_defaults(func=_cmd_import)

    p = sub.add_parser("compile", help="generate C for a spec and build its library")
    p.add_argument("spec")
    p.add_argument("-o", "--output", type=folder_to_write, help="also write the generated C into this folder")
    p.add_argument("--mode", choices=("motor", "ideal"))
    p.add_argument("--rebuild", choices=("auto", "always", "never"), default="auto")
    p.set_defaults(func=_cmd_compile)

    p = sub.add_parser("simulate", help="simulate a spec with the compiled C integrator")
    p.add_argument("spec")
    p.add_argument("--t-end", type=positive_number, default=3.0, help="final time [s] (default 3)")
    p.add_argument("--dt", type=positive_number, default=None, help="output spacing [s] (default t_end/1000)")
    p.add_argument("--rtol", type=positive_number, default=1e-6)
    p.add_argument("--atol", type=positive_number, default=1e-8)
    p.add_argument("--max-steps", type=positive_integer, default=None,
                   help="budget of integrator steps (default: simulate()'s; a long run or a measured input may need "
                        "more)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a parameter, e.g. motors.m1.gear=150 or m1.La='10 mH' (repeatable)")
    p.add_argument("--mode", choices=("motor", "ideal"), help="motors, or ideal torques (seed's comparison)")
    p.add_argument("--rebuild", choices=("auto", "always", "never"), default="auto")
    p.add_argument("--out", type=result_to_write, help="write the result: CSV (.csv, or no suffix), or numpy (.npz)")
    p.add_argument("--plot", type=figure_to_write, help="write a PNG of angles, currents, torques and voltages")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("compare", help="simulate with motors and with ideal torques; CSV, figures, summary")
    p.add_argument("spec")
    p.add_argument("--t-end", type=positive_number, default=3.0, help="final time [s] (default 3)")
    p.add_argument("--dt", type=positive_number, default=1e-3, help="output spacing [s] (default 1e-3)")
    p.add_argument("--rtol", type=positive_number, default=1e-6)
    p.add_argument("--atol", type=positive_number, default=1e-8)
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a parameter in both runs")
    p.add_argument("--rebuild", choices=("auto", "always", "never"), default="auto")
    p.add_argument("--out", type=folder_to_write, help="output folder (default compare-<spec name>)")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("animate", help="draw the bodies' shapes and markers over a run as a GIF (or MP4)")
    p.add_argument("spec")
    p.add_argument("--result", type=str, help="a result of `emdyn simulate --out` (.csv or .npz) or the CSV of "
                                             "`emdyn compare` (default: simulate)")
    p.add_argument("--run", choices=("motor", "ideal", "both"),
                   help="which run (a compare CSV holds both; without --result: which mode to simulate)")
    p.add_argument("--t-end", type=positive_number, default=3.0, help="final time when simulating [s] (default 3)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a parameter")
    p.add_argument("--frames", type=positive_integer, default=60)
    p.add_argument("--fps", type=positive_integer, default=20)
    p.add_argument("--up", choices=UP_CHOICES,
                   help="world direction drawn vertical, e.g. --up=-y (default: against gravity)")
    p.add_argument("--out", required=True, type=animation_to_write, help="robot.gif (or .mp4, with ffmpeg)")
    p.set_defaults(func=_cmd_animate)

    p = sub.add_parser("optimize", help="design driver input voltages for a task (IPOPT), verify them in C",
                       epilog=f"exit status: 0 solved and verified; {VERIFICATION_FAILED} solved, but the C "
                              "re-simulation breaks a limit or strays from the optimized motion (outputs still "
                              "written); 1 not solved or another error; 2 a task, spec or usage error")
    p.add_argument("task", help="task file (format: emdyn-task/1) naming a spec")
    p.add_argument("--out", type=folder_to_write,
                   help="folder for the optimized inputs as CSV tables and a spec snippet")
    p.add_argument("--plot", type=figure_to_write,
                   help="write a PNG of voltages, currents, torques and motion against bounds")
    p.set_defaults(func=_cmd_optimize)

    p = sub.add_parser("modes", help="linearize at a point; natural frequencies, damping, mode kinds and shapes")
    p.add_argument("spec")
    p.add_argument("--n", type=positive_integer, default=None, help="list only the first N modes (default all)")
    p.add_argument("--at", choices=("x0", "equilibrium"), default="x0",
                   help="operating point: the spec's start (default) or the static equilibrium with zero inputs")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a parameter")
    p.add_argument("--mode", choices=("motor", "ideal"), help="override the spec's mode")
    p.add_argument("--plot", type=figure_to_write, help="write a PNG of the first mode shapes")
    p.add_argument("--n-plot", type=positive_integer, default=4, help="mode shapes drawn (default 4)")
    p.set_defaults(func=_cmd_modes)
    return parser


def _log_decisions() -> None:
    """INFO records of the ``emdyn`` loggers to stderr (warnings reach it anyway)."""
    import logging

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
    logger = logging.getLogger("emdyn")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning on the command line: ``emdyn: warning: ...`` (the file and line of a
    Python warning would point into the emdyn script, not at the user's spec)."""
    print(f"emdyn: warning: {message}", file=sys.stderr)


def main(argv=None) -> int:
    """Entry point of the ``emdyn`` command; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.verbose:
        _log_decisions()
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        return _run(args)


def _run(args) -> int:
    try:
        return args.func(args)
    except (SpecError, UsageError) as exc:
        print(f"emdyn: {exc}", file=sys.stderr)
        return 2
    except EmdynError as exc:
        print(f"emdyn: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # a file that could not be read or written after all (disk full, ...)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"emdyn: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # during a compile, a load or a write: files are replaced whole or not at all
        print("emdyn: interrupted (Ctrl-C); no file half written", file=sys.stderr)
        return INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
