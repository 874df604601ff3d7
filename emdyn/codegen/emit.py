"""Model -> C source: CasADi-generated functions and the runtime descriptor.

For a model named ``robot3`` the emitted files are::

    robot3_residual.c/.h    CasADi C of emdyn_robot3_residual (and a loop model's
                            init_residual, monitor, project)
    robot3_newton.c/.h      CasADi C of emdyn_robot3_newton (and init_newton)
    robot3_outputs.c/.h     CasADi C of emdyn_robot3_outputs
    robot3_model.c          const emdyn_model emdyn_robot3_model = {...}

With the kernel backend the residual and Newton functions are ``residual_rest`` and
``newton_rest``, without the mechanism's ID(q, v, a): the C kernel (runtime/rbd.c)
evaluates it from the rigid-body tables in the descriptor.

The Newton matrices are most of a model's C; in their own file they compile beside the
rest on a second core, in a wall time close to that of the other three files
(benchmarks/README.md, "Design measurements: Parallel compile").

Every exported symbol carries the model prefix ``emdyn_<name>_`` so several models link
into one program (``<name>_ideal`` for a model in ideal-torque mode, so one spec's two modes
do too). Emission is deterministic: the same spec and emdyn (and CasADi)
version give byte-identical files (CasADi's output is a pure function of the graph;
numbers are printed with ``repr``, which round-trips).
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from emdyn._version import __version__
from emdyn.codegen.c_text import c_array, c_double, c_identifier, c_string, initializer
from emdyn.codegen.rbd_tables import coupling_name, tables_from_dae
from emdyn.codegen.rbd_tables import to_c as rbd_to_c
from emdyn.codegen.signals_c import signal_to_c

CASADI_OPTIONS = {"with_header": True, "casadi_int": "long long int", "casadi_real": "double"}
#: A loop model's extra functions, by the file they go to (see generate).
LOOP_RESIDUAL_FUNCTIONS = ("init_residual", "monitor", "project")
LOOP_NEWTON_FUNCTIONS = ("init_newton",)
#: A loop's singularity ratio det(J J^T)/det(J0 J0^T) below this stops the run: the
#: constraint Jacobian has lost rank to ~1e-3 of its start (dead or change point).
MONITOR_THRESHOLD = 1e-6
#: The descriptor lists the spec inputs' breakpoints up to this time [s] (an expression
#: such as floor(t) jumps infinitely often); the standalone main warns beyond it.
BREAKPOINT_HORIZON = 3600.0
#: Most breakpoints listed in a descriptor (one double each in the generated C), the
#: shortest horizon [s] listed, and the relative slack that keeps a jump at the horizon in.
MAX_LISTED_BREAKPOINTS = 10_000
MIN_LISTED_HORIZON = 1e-6
BREAKPOINT_SLACK = 1e-12


@dataclass(frozen=True)
class GeneratedModel:
    """The C of one model.

    Attributes
    ----------
    name : str
        Model (spec) name.
    prefix : str
        Symbol prefix, ``emdyn_<name>_``.
    files : dict of str -> str
        File name -> text.
    """

    name: str
    prefix: str
    files: dict

    @property
    def descriptor(self) -> str:
        """C symbol of the ``emdyn_model`` descriptor."""
        return descriptor_symbol(self.prefix)


#: Appended to the C name of a model in ideal-torque mode: its motor and ideal builds
#: then link into one program (without it, one spec's two modes would have the same symbols).
IDEAL_SUFFIX = "_ideal"


def c_name(dae) -> str:
    """The C identifier of a DAE's files and symbols: the spec name, with
    :data:`IDEAL_SUFFIX` in ideal-torque mode."""
    return c_identifier(dae.name) + (IDEAL_SUFFIX if dae.mode == "ideal" else "")


def descriptor_symbol(prefix: str) -> str:
    """C symbol of the ``emdyn_model`` descriptor of the model whose symbols start ``prefix``."""
    return f"{prefix}model"


def model_prefix(name: str) -> str:
    return f"emdyn_{c_identifier(name)}_"


def generate(dae) -> GeneratedModel:
    """Emit the C of a :class:`~emdyn.model.dae.SymbolicDAE` (a model's ``dae``)."""
    name = c_name(dae)
    prefix = model_prefix(name)
    kernel = dae.backend == "kernel"
    residual = ("residual_rest" if kernel else "residual",) + (LOOP_RESIDUAL_FUNCTIONS if dae.has_loops else ())
    newton = ("newton_rest" if kernel else "newton",) + (LOOP_NEWTON_FUNCTIONS if dae.has_loops else ())
    groups = tuple(f"outputs_{k}" for k in range(len(dae.output_groups)))
    fns = dae.functions(prefix, residual + newton + (groups or ("outputs",)))
    files = _casadi_files(f"{name}_residual", [fns[f] for f in residual])
    newton_files = _casadi_files(f"{name}_newton", [fns[f] for f in newton])
    if not kernel:
        # the symbolic Newton matrix is most of a small model's compile time and is evaluated
        # about once per ten residuals: at -O1 it compiles in 0.66x the time of -Os (5-6 DOF)
        # with the run as fast (benchmarks/README.md, "Design measurements: Newton file at -O1")
        newton_files[f"{name}_newton.c"] = NEWTON_PRAGMA + newton_files[f"{name}_newton.c"]
    files.update(newton_files)
    # The named outputs are evaluated once per output time, not per step, yet they are
    # most of the C of a large model and of its compile time: their own file, compiled
    # without optimisation once it is large, where that cuts the compile time most.
    # Small ones keep the flags: unoptimised they would evaluate markedly slower, with
    # nothing to gain at compile time (benchmarks/README.md, "Design measurements:
    # Unoptimised outputs file").
    # (a loop-free model's outputs as groups: one signal is read without the others)
    out_files = _casadi_files(f"{name}_outputs", [fns[f] for f in (groups or ("outputs",))])
    out_c = f"{name}_outputs.c"
    if len(out_files[out_c]) > UNOPTIMIZED_OUTPUTS_BYTES:
        out_files[out_c] = UNOPTIMIZED_PRAGMA + out_files[out_c]
    files.update(out_files)
    files[f"{name}_model.c"] = _descriptor(dae, name, prefix)
    return GeneratedModel(dae.name, prefix, files)


def _casadi_files(basename: str, functions) -> dict:
    """CasADi C and header of ``functions`` as {file name: text}."""
    cg = ca.CodeGenerator(basename, CASADI_OPTIONS)
    for f in functions:
        cg.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(tmp + "/")
        return {p.name: p.read_text() for p in sorted(Path(tmp).iterdir())}


#: Compile the symbolic Newton matrix's file at -O1 whatever the command line says (gcc; other
#: compilers keep the command line's level).
NEWTON_PRAGMA = """/* emdyn: the Newton matrix is evaluated about once per ten residuals; compile it at -O1 */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize ("O1")
#endif
"""
#: Outputs C larger than this is compiled unoptimised (see generate).
UNOPTIMIZED_OUTPUTS_BYTES = 150_000
#: Compile the file it heads without optimisation, whatever the command line says.
UNOPTIMIZED_PRAGMA = """/* emdyn: outputs are evaluated at output times only; compile them unoptimised */
#if defined(__clang__)
#pragma clang optimize off
#elif defined(__GNUC__)
#pragma GCC optimize ("O0")
#endif
"""


#: The file beside a model's C that records what wrote it: CasADi's code generator decides
#: most of the text, so a byte-for-byte check of committed C is meaningful only where the
#: same CasADi runs.
GENERATOR_RECORD = "generator.json"


def generator_record() -> str:
    """The text of :data:`GENERATOR_RECORD` for C emitted by this process."""
    return json.dumps({"casadi": ca.__version__, "emdyn": __version__}, indent=1, sort_keys=True) + "\n"


def write(generated: GeneratedModel, directory) -> list:
    """Write the files and :data:`GENERATOR_RECORD` into ``directory``, each atomically (a
    temporary + rename); files not changed are left untouched. Returns the paths written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for fname, text in {**generated.files, GENERATOR_RECORD: generator_record()}.items():
        target = directory / fname
        if target.exists() and target.read_text() == text:
            continue
        with tempfile.NamedTemporaryFile("w", dir=directory, prefix=f".{fname}.", delete=False) as fh:
            fh.write(text)
        os.chmod(fh.name, 0o644)  # NamedTemporaryFile makes it private (0600)
        Path(fh.name).replace(target)
        written.append(target)
    return written


def stale_files(generated: GeneratedModel, directory) -> list:
    """Files in ``directory`` named like this model's C (``<name>_*.c`` or ``.h``) that
    ``generated`` does not contain: left by an earlier emdyn, they would be compiled too."""
    name = c_identifier(generated.name)
    return sorted(p for pattern in (f"{name}_*.c", f"{name}_*.h") for p in Path(directory).glob(pattern)
                  if p.name not in generated.files)


def _names(cname: str, names) -> str:
    return c_array("char *const", cname, list(names), c_string)


def breakpoint_listing(dae) -> tuple[float, tuple]:
    """The horizon [s] and the input breakpoints in (0, horizon] that the descriptor lists
    for the standalone simulator (runtime/programs/main.c warns past the horizon; Python
    lists its own for each run): BREAKPOINT_HORIZON, halved until at most
    MAX_LISTED_BREAKPOINTS fit (a floor(100 t) input jumps 360 000 times in an hour: it
    would not compile, or not soon)."""
    horizon = BREAKPOINT_HORIZON
    while horizon >= MIN_LISTED_HORIZON:
        try:
            breakpoints = dae.breakpoints(horizon * (1.0 + BREAKPOINT_SLACK))
        except ValueError:  # more jumps than expressions.discontinuities lists at all
            breakpoints = None
        if breakpoints is not None and len(breakpoints) <= MAX_LISTED_BREAKPOINTS:
            return horizon, tuple(breakpoints)
        horizon /= 2
    return 0.0, ()  # jumps faster than ~1e10 per second: none listed (main.c warns for any t_end)


def _function(prefix: str, f: str) -> str:
    """An ``emdyn_function`` initialiser of the CasADi function ``<prefix><f>``."""
    return "{" + initializer("emdyn_function", {"eval": f"{prefix}{f}", "work": f"{prefix}{f}_work",
                                                "sparsity_out": f"{prefix}{f}_sparsity_out"}) + "}"


#: An absent ``emdyn_function`` (a model without loops has no monitor or projection).
NO_FUNCTION = "{" + initializer("emdyn_function", {"eval": "0", "work": "0", "sparsity_out": "0"}) + "}"


def _descriptor(dae, name: str, prefix: str) -> str:
    # the runtime solves for the consistent derivative; xd0 is only its initial guess
    x0 = list(dae.x0)
    xd0 = [0.0] * len(x0)
    states = dae.states
    horizon, breakpoints = breakpoint_listing(dae)
    # block structure of the kinematic rows (loops add Phi_q^T mu there: dense solve)
    qblocks = [v for block in dae.joint_blocks for v in block]
    loops = dae.loops
    lines = [
        "/* emdyn model descriptor, generated by emdyn.codegen.emit; do not edit. */",
        "#include <math.h>",
        '#include "emdyn_model.h"',
        f'#include "{name}_residual.h"',
        f'#include "{name}_newton.h"',
        f'#include "{name}_outputs.h"',
        "",
        _names("state_names", dae.state_names),
        _names("output_names", dae.output_names),
        _names("param_names", dae.parameters.names),
        _names("input_names", [i.name for i in dae.inputs]),
        c_array("double", "p_default", list(dae.parameters.values), c_double),
        c_array("double", "x0", x0, c_double),
        c_array("double", "xd0", xd0, c_double),
        c_array("int", "algebraic", [int(s.algebraic) for s in states], str),
        c_array("int", "error_mask", [int(s.error_test) for s in states], str),
        c_array("double", "breakpoints", list(breakpoints), c_double),
        _names("monitor_names", list(loops.cut_names)),
        c_array("int", "index2", [int(s.kind in ("lambda", "mu")) for s in states], str),
        c_array("int", "constraint_rows", [int(r) for r in dae.constraint_rows], str),
        c_array("int", "dep_q", list(loops.dependent_q), str),
        c_array("int", "dep_v", [dae.nq + i for i in loops.dependent_v], str),
        c_array("int", "qblock", qblocks, str),
    ]
    for k, inp in enumerate(dae.inputs):
        lines.append(signal_to_c(inp.signal, f"input_{k}").rstrip())
    kernel = dae.backend == "kernel"
    tables = tables_from_dae(dae) if kernel else None
    if kernel:
        lines.append(rbd_to_c(tables, "tree_").rstrip())
    if dae.output_groups:
        starts = [a for a, _ in dae.output_groups] + [dae.output_groups[-1][1]]
        lines.append(c_array("int", "output_group_start", starts, str))
        fns = ", ".join(_function(prefix, f"outputs_{k}") for k in range(len(dae.output_groups)))
        lines.append(f"static const emdyn_function output_groups[{len(dae.output_groups)}] = {{{fns}}};")
    refs = [f"&input_{k}" for k in range(len(dae.inputs))]
    lines.append(f"static const emdyn_signal *const inputs[{max(len(refs), 1)}] = "
                 f"{{{', '.join(refs) if refs else '0'}}};")
    residual = "residual_rest" if kernel else "residual"
    newton = "newton_rest" if kernel else "newton"
    fields = {
        "name": c_string(dae.name),
        "nx": len(states), "np": len(dae.parameters), "nu": len(dae.inputs), "ny": len(dae.output_names),
        "residual": _function(prefix, residual), "newton": _function(prefix, newton),
        "outputs": NO_FUNCTION if dae.output_groups else _function(prefix, "outputs"),
        "n_output_groups": len(dae.output_groups),
        "output_groups": "output_groups" if dae.output_groups else "0",
        "output_group_start": "output_group_start" if dae.output_groups else "0",
        "state_names": "state_names", "output_names": "output_names", "param_names": "param_names",
        "input_names": "input_names", "p_default": "p_default", "x0": "x0", "xd0": "xd0",
        "algebraic": "algebraic", "error_mask": "error_mask", "inputs": "inputs",
        "n_breakpoints": len(breakpoints), "breakpoints": "breakpoints", "breakpoint_horizon": c_double(horizon),
        "init_residual": _function(prefix, "init_residual" if dae.has_loops else residual),
        "init_newton": _function(prefix, "init_newton" if dae.has_loops else newton),
        "monitor": _function(prefix, "monitor") if dae.has_loops else NO_FUNCTION,
        "n_monitor": len(loops.cut_names), "monitor_names": "monitor_names",
        "monitor_threshold": c_double(MONITOR_THRESHOLD),
        "index2": "index2", "constraint_rows": "constraint_rows",
        "project": _function(prefix, "project") if dae.has_loops else NO_FUNCTION,
        "n_dep": len(loops.dependent_q), "dep_q": "dep_q", "dep_v": "dep_v",
        "rbd": "&tree_rbd_model" if kernel else "0",
        "coupling": f"&{coupling_name('tree_')}" if kernel and tables["coupling"] is not None else "0",
        "nq": dae.nq, "n_qblocks": len(qblocks) // 4, "qblock": "qblock",
    }
    body = initializer("emdyn_model", {k: str(v) for k, v in fields.items()}, separator=",\n    ")
    lines += ["", f"const emdyn_model {descriptor_symbol(prefix)} = {{", f"    {body},", "};", ""]
    return "\n".join(lines)
