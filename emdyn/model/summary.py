"""Plain-text summary of a model, as ``emdyn check`` prints it."""

from __future__ import annotations

from emdyn.spec.schema import JointFriction


def _vector(values) -> str:
    """``[0.102222, 0.05, 0]``: six significant digits, as a spec would give them."""
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


def _input_kind(inp) -> str:
    """The spec's name of an input's type: ``ConstantInput`` -> ``constant`` (a SineInput
    of kind cos is the spec's ``cosine``)."""
    if getattr(inp, "kind", None) == "cos":
        return "cosine"
    name = type(inp).__name__
    return name[:-len("Input")].lower() if name.endswith("Input") else name


def describe(model) -> str:
    """Bodies (flexible ones too), joints, DOF, loops, force elements, motors, states, inputs,
    parameters (with units), outputs, defaults applied and warnings."""
    spec, tree = model.spec, model.tree
    dof = tree.nv - len(model.loops.rows)  # each independent closure row removes one
    out = [f"{spec.name} ({spec.file}): {len(spec.bodies)} bodies, {len(spec.joints)} joints, "
           f"{dof} DOF, {len(spec.motors)} motors, mode {spec.mode}"]
    out.append("bodies:")
    for b in spec.bodies:
        shape = f", {b.shape.kind} {_vector(b.shape.size)} m" if b.shape else ""
        marks = f", markers {[m.name for m in b.markers]}" if b.markers else ""
        out.append(f"  {b.name}: {b.mass:g} kg, com {_vector(b.com)} m{shape}{marks}")
    for e in spec.flexible:
        b = e.beam
        how = f"calibrated to {b.first_frequency:g} Hz" if b.first_frequency else "stiffness given"
        out.append(f"  {b.name}: flexible {b.length:g} x {b.width:g} x {b.thickness:g} m, {b.mass:g} kg, "
                   f"{b.elements} elements -> {len(e.node_bodies)} lumped masses "
                   f"({', '.join(e.node_bodies[:3])}, ...), {len(e.joints)} hinge joints, "
                   f"EI_y {e.stiffness[0]:.5g}, EI_z {e.stiffness[1]:.5g}, GJ {e.stiffness[2]:.5g} N*m^2 ({how}); "
                   f"clamped frequencies {', '.join(f'{f:.4g}' for f in e.frequencies[:4])} Hz")
    out.append("joints:")
    for lk in tree.links:
        j = lk.joint
        state = "locked" if j.locked else f"{lk.nv} DOF"
        if j.mimic is not None:
            state = f"mimics {j.mimic.joint} (x {j.mimic.multiplier:g} {j.mimic.offset:+g})"
        axis = f" axis {[round(a, 6) for a in j.axis]}" if j.type in ("revolute", "prismatic") else ""
        out.append(f"  {j.name}: {j.type} {j.parent} -> {j.child}{axis}, {state}{_limits(j.limits)}")
    if model.has_loops:
        lp = model.loops
        names = model.state_names
        out.append(f"loops ({len(spec.cut_joints)} cut joint(s), index_reduction: {spec.index_reduction}):")
        for j in spec.cut_joints:
            kept = [r for c, r in lp.rows if c == j.name]
            dropped = [r for c, r in lp.dropped if c == j.name]
            out.append(f"  {j.name}: {j.type} cut {j.parent} -> {j.child}; rows kept {kept}"
                       + (f", redundant at the start {dropped}" if dropped else ""))
        out.append(f"  dependent coordinates: {[names[i] for i in lp.dependent_q]} (assembled from the loop; "
                   f"the others are independent)")
    if spec.force_elements:
        out.append("force elements:")
        for f in spec.force_elements:
            if isinstance(f, JointFriction):
                out.append(f"  {f.name}: joint_friction on {f.joint}, viscous {f.viscous:g}, coulomb {f.coulomb:g}")
            else:
                out.append(f"  {f.name}: spring_damper on {f.joint}, k {f.stiffness:g}, c {f.damping:g}")
    if spec.motors:
        out.append("motors:")
        for m in spec.motors:
            cat = f" ({m.catalog})" if m.catalog else ""
            out.append(f"  {m.name}{cat}: joint {m.joint}, gear {m.gear:g}, driver {m.driver.type}, "
                       f"command {m.command}, input {_input_kind(m.input)}")
    out.append(f"states ({len(model.states)}):")
    out.append("  " + ", ".join(f"{s.name} [{s.unit}]{' (algebraic)' if s.algebraic else ''}"
                                for s in model.states))
    if model.inputs:
        out.append("inputs: " + ", ".join(f"{i.name} [{i.unit}]" for i in model.inputs))
    out.append(f"parameters ({len(model.parameters)}):")
    width = max((len(p.name) for p in model.parameters.entries), default=0)
    for p in model.parameters.entries:
        out.append(f"  {p.name:<{width}}  {p.value:<14.8g} {p.unit}")
    out.append(f"outputs ({len(model.output_names)}): " + ", ".join(model.output_names))
    if spec.defaults:
        out.append("defaults applied:")
        out += [f"  {d}" for d in spec.defaults]
    if spec.dropped:
        out.append(f"not kept ({len(spec.dropped)}):")
        out += [f"  {d}" for d in spec.dropped]
    if spec.warnings:
        out.append("warnings:")
        out += [f"  {w}" for w in spec.warnings]
    return "\n".join(out)


def _limits(limits) -> str:
    if limits is None:
        return ""
    parts = []
    if limits.position is not None:
        parts.append(f"position [{limits.position[0]:g}, {limits.position[1]:g}]")
    if limits.velocity is not None:
        parts.append(f"velocity {limits.velocity:g}")
    if limits.effort is not None:
        parts.append(f"effort {limits.effort:g}")
    return f", limits {', '.join(parts)}" if parts else ""
