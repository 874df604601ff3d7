"""One test per class of spec error: each names file, line and field, and suggests names.

Messages are asserted verbatim where they are the interface (MuJoCo's practice), by
substring where they carry computed numbers.
"""

from __future__ import annotations

import os

import pytest

import emdyn
from emdyn.errors import SpecError
from emdyn.spec.loader import load_spec, shipped_catalog

from conftest import SPECS

CATALOG = shipped_catalog()

GOOD = """
format: emdyn/1
gravity: [0, -9.81, 0]
bodies:
  arm:
    mass: 2 kg
    shape: {type: box, size: [0.4, 0.05, 0.05], center: [0.2, 0, 0]}
joints:
  j1:
    type: revolute
    parent: world
    child: arm
    axis: [0, 0, 1]
motors:
  m1:
    catalog: be343j
    joint: j1
    gear: 50
    driver: voltage
    input: 12 V
"""


def line_of(path, needle):
    """1-based line of the first line of the file containing ``needle``."""
    lines = path.read_text().splitlines()
    return next(i + 1 for i, text in enumerate(lines) if needle in text)


def issues_of(path):
    with pytest.raises(SpecError) as info:
        load_spec(path)
    return info.value.issues


def one_issue(path):
    issues = issues_of(path)
    assert len(issues) == 1, [str(i) for i in issues]
    return issues[0]


def test_good_spec_loads(write_spec):
    spec = load_spec(write_spec(GOOD))
    assert spec.motors[0].gear == 50 and spec.motors[0].Ra == 0.96


def test_unknown_key_suggests_nearest(write_spec):
    path = write_spec(GOOD.replace("    gear: 50", "    gearr: 50"))
    issues = issues_of(path)
    issue = issues[0]
    assert {i.message for i in issues[1:]} == {
        "missing motor field 'gear' [dimensionless] (not in catalogue entry 'be343j')"}
    assert issue.line == line_of(path, "gearr") and issue.field == "motors.m1.gearr"
    assert issue.message.startswith("unknown field 'gearr'; did you mean 'gear'?")
    assert issue.file.endswith("spec.yaml")


def test_misspelled_reference_suggests_nearest(write_spec):
    path = write_spec(GOOD.replace("child: arm", "child: amr"))
    issue = one_issue(path)
    assert (issue.line, issue.field) == (line_of(path, "child: amr"), "joints.j1.child")
    assert issue.message == "unknown body 'amr'; did you mean 'arm'? Valid: [arm]"
    path = write_spec(GOOD.replace("joint: j1", "joint: j2"))
    issue = one_issue(path)
    assert (issue.line, issue.field) == (line_of(path, "joint: j2"), "motors.m1.joint")
    assert "did you mean 'j1'?" in issue.message


def test_missing_required_field(write_spec):
    path = write_spec(GOOD.replace("    type: revolute\n", ""))
    issue = one_issue(path)
    assert (issue.line, issue.field, issue.message) == (line_of(path, "  j1:"), "joints.j1",
                                                        "missing required field 'type'")


def test_unit_of_wrong_dimension(write_spec):
    path = write_spec(GOOD.replace("mass: 2 kg", "mass: 2 m"))
    issue = one_issue(path)
    assert (issue.line, issue.field) == (line_of(path, "mass: 2 m"), "bodies.arm.mass")
    assert "expected mass in kg" in issue.message


def test_unknown_unit(write_spec):
    issue = one_issue(write_spec(GOOD.replace("input: 12 V", "input: {type: constant, value: 12 Vlt}")))
    assert issue.field == "motors.m1.input.value" and "unknown unit 'Vlt'" in issue.message


def test_negative_mass(write_spec):
    path = write_spec(GOOD.replace("mass: 2 kg", "mass: -2 kg"))
    issue = one_issue(path)
    assert (issue.line, issue.field, issue.message) == (line_of(path, "mass: -2"), "bodies.arm.mass",
                                                        "must be >= 0, got '-2 kg'")


def test_inertia_not_positive_semidefinite(write_spec):
    spec = GOOD.replace("    shape: {type: box, size: [0.4, 0.05, 0.05], center: [0.2, 0, 0]}",
                        "    inertia: {xx: 0.1, yy: -0.1, zz: 0.1}")
    path = write_spec(spec)
    issue = one_issue(path)
    assert (issue.line, issue.field) == (line_of(path, "inertia:"), "bodies.arm.inertia")
    assert "must be positive semidefinite" in issue.message


@pytest.mark.parametrize("inertia", ["{xx: 0, yy: 0, zz: 0}", "{xx: 0.02, yy: 0, zz: 0.02}"])
def test_a_point_mass_or_a_thin_rod_is_a_body_with_a_warning(write_spec, inertia):
    """A point mass (zero inertia) or an explicitly thin rod: accepted, as shape: rod was
    (they were refused as not positive definite), with a warning about a joint turning
    the body alone about an axis of zero moment."""
    spec = GOOD.replace("    shape: {type: box, size: [0.4, 0.05, 0.05], center: [0.2, 0, 0]}",
                        f"    inertia: {inertia}\n    com: [0.3, 0, 0]")
    model = emdyn.load(write_spec(spec))
    # the mechanism's mass matrix (rotor inertia apart): m r^2 + I_zz
    assert model.mass_matrix([0.0])[0, 0] == pytest.approx(2 * 0.3**2 + model.spec.bodies[0].inertia[2][2])
    assert any("bodies.arm.inertia: singular inertia" in w for w in model.spec.warnings), model.spec.warnings


def test_inertia_triangle_inequality(write_spec):
    spec = GOOD.replace("    shape: {type: box, size: [0.4, 0.05, 0.05], center: [0.2, 0, 0]}",
                        "    inertia: {xx: 0.1, yy: 0.1, zz: 0.3}")
    issue = one_issue(write_spec(spec))
    assert issue.field == "bodies.arm.inertia" and "triangle inequality" in issue.message


def test_zero_gear_and_zero_axis(write_spec):
    path = write_spec(GOOD.replace("gear: 50", "gear: 0").replace("axis: [0, 0, 1]", "axis: [0, 0, 0]"))
    issues = issues_of(path)
    got = {(i.line, i.field, i.message) for i in issues}
    assert (line_of(path, "axis:"), "joints.j1.axis", "axis must be non-zero") in got
    assert (line_of(path, "gear: 0"), "motors.m1.gear", "must be non-zero") in got
    assert len(issues) == 2  # every problem at once


def test_body_not_connected(write_spec):
    spec = GOOD.replace("joints:", "  loose:\n    mass: 1\n    inertia: {xx: 1, yy: 1, zz: 1}\njoints:")
    path = write_spec(spec)
    issue = one_issue(path)
    assert issue.field == "bodies.loose" and issue.line == line_of(path, "loose:")
    assert "not connected" in issue.message


def test_body_with_two_parents(write_spec):
    spec = GOOD.replace("motors:", """  j2:
    type: revolute
    parent: world
    child: arm
    axis: [1, 0, 0]
motors:""")
    path = write_spec(spec)
    issue = one_issue(path)
    assert (issue.line, issue.field) == (line_of(path, "  j2:") + 3, "joints.j2.child")
    assert "already has parent joint 'j1'" in issue.message and "loop" in issue.message


def test_cycle_without_world(write_spec):
    spec = """
format: emdyn/1
bodies:
  a: {mass: 1, inertia: {xx: 1, yy: 1, zz: 1}}
  b: {mass: 1, inertia: {xx: 1, yy: 1, zz: 1}}
joints:
  ja: {type: fixed, parent: b, child: a}
  jb: {type: fixed, parent: a, child: b}
"""
    issues = issues_of(write_spec(spec))
    assert any("cycle" in i.message and i.field.startswith("joints.") for i in issues)


def test_duplicate_key_and_invalid_yaml(write_spec):
    path = write_spec(GOOD.replace("    gear: 50", "    gear: 50\n    gear: 60"))
    issue = one_issue(path)
    first = line_of(path, "gear: 50")
    assert (issue.line, issue.field) == (first + 1, "motors.m1.gear")
    assert issue.message == f"duplicate key 'gear' (first at line {first})"
    issue = one_issue(write_spec("format: emdyn/1\nbodies: [\n"))
    assert (issue.line, issue.field) == (3, "bodies") and issue.message.startswith("invalid YAML")  # at the end
    # a syntax error names the field whose value is broken and the line it starts on
    path = write_spec(GOOD.replace("mass: 2 kg", "mass: [2 kg"))
    issue = one_issue(path)
    assert (issue.line, issue.field) == (line_of(path, "mass: [2 kg"), "bodies.arm.mass")
    line = line_of(path, "mass: [2 kg") + 1
    assert issue.message == (f"invalid YAML: expected ',' or ']', but got ':' on line {line}"
                             f" (while parsing a flow sequence that starts on this line)")
    issue = one_issue(write_spec(GOOD.replace("    mass: 2 kg", "\tmass: 2 kg")))
    assert issue.field == "bodies.arm" and "'\\t'" in issue.message
    issue = one_issue(write_spec("[\n"))
    assert issue.field == "<yaml>"  # no key before it


def test_unsafe_yaml_tag_is_rejected(write_spec):
    issue = one_issue(write_spec(GOOD.replace("input: 12 V", "input: !!python/object/apply:os.system ['ls']")))
    assert issue.message == "unsupported YAML tag 'tag:yaml.org,2002:python/object/apply:os.system'"


def test_expression_injection_is_rejected(write_spec):
    for text, what in [("__import__('os')", "__import__"), ("os.system('ls')", "os"), ("t.real", ".")]:
        path = write_spec(GOOD.replace("input: 12 V", f'input: "{text}"'))
        issue = one_issue(path)
        assert issue.field == "motors.m1.input" and issue.line == line_of(path, "input:")
        assert issue.message.startswith("invalid input expression") and what in issue.message


def test_unknown_catalog_entry(write_spec):
    issue = one_issue(write_spec(GOOD.replace("catalog: be343j", "catalog: be343k")))
    assert issue.field == "motors.m1.catalog" and "did you mean 'be343j'?" in issue.message


def test_catalog_path_traversal_is_rejected(write_spec):
    issue = one_issue(write_spec(GOOD.replace("catalog: be343j", "catalog: ../../etc/passwd")))
    assert issue.field == "motors.m1.catalog" and "plain name" in issue.message


def test_names_must_be_identifiers_and_unique(write_spec):
    issues = issues_of(write_spec(GOOD.replace("  m1:", "  arm:")))
    assert any(i.field == "motors.arm" and "already used in bodies" in i.message for i in issues)
    issues = issues_of(write_spec(GOOD.replace("  m1:", '  "m1*/":')))
    assert any("must start with an ASCII letter or '_'" in i.message for i in issues)


def test_many_problems_reported_together(write_spec):
    spec = GOOD.replace("gear: 50", "gear: 0").replace("mass: 2 kg", "mass: 2 s").replace("child: arm", "child: x")
    issues = issues_of(write_spec(spec))
    assert {i.field for i in issues} >= {"motors.m1.gear", "bodies.arm.mass", "joints.j1.child"}
    text = str(SpecError(issues))
    assert text.startswith(f"{len(issues)} problems in spec:")


def test_ka_kb_mismatch_warns_with_the_power(write_spec):
    spec = load_spec(write_spec(GOOD))
    (warning,) = spec.warnings
    assert "motors.m1.Ka" in warning and "(Ka - Kb)*w*i = +0.066*w*i W" in warning
    assert load_spec(write_spec(GOOD.replace("gear: 50", "gear: 50\n    Ka: 0.402"))).warnings == ()


def test_cli_check_exit_status(write_spec, capsys):
    from emdyn.cli.main import main

    assert main(["check", str(write_spec(GOOD))]) == 0
    out = capsys.readouterr().out
    assert "1 DOF" in out and "motors.m1.gear" in out and "defaults applied:" in out
    assert main(["check", str(write_spec(GOOD.replace("gear: 50", "gear: 0")))]) == 2
    err = capsys.readouterr().err
    assert "motors.m1.gear: must be non-zero" in err


def test_load_via_package_api(write_spec):
    model = emdyn.load(write_spec(GOOD), mode="ideal")
    assert model.spec.mode == "ideal" and model.state_names == ("j1.q", "j1.qd")


def test_valid_names_are_listed_once(write_spec):
    """A key that is both required and optional (a motor's 'driver') is shown once."""
    path = write_spec(GOOD.replace("    gear: 50", "    gearr: 50"))
    issue = next(i for i in issues_of(path) if "unknown field" in i.message)
    valid = issue.message.split("Valid: [")[1].rstrip("]").split(", ")
    assert "driver" in valid and len(valid) == len(set(valid)), valid


def test_an_error_in_a_shared_catalogue_file_is_reported_once(tmp_path):
    """robot3's three motors share motors/be343j.yaml: a bad value there is one problem."""
    import shutil

    (tmp_path / "motors").mkdir()
    catalogue = (CATALOG / "be343j.yaml").read_text()
    bad = catalogue.replace("Ra: ", "Ra: -", 1)
    assert bad != catalogue
    (tmp_path / "motors" / "be343j.yaml").write_text(bad)
    shutil.copy(SPECS / "robot3.yaml", tmp_path / "robot3.yaml")
    issues = issues_of(tmp_path / "robot3.yaml")
    ra = [i for i in issues if i.field.endswith("Ra")]
    assert len(ra) == 1 and "must be > 0" in ra[0].message and ra[0].file.endswith("be343j.yaml"), issues


def test_a_model_name_too_long_for_file_names(write_spec):
    issue = one_issue(write_spec(GOOD.replace("format: emdyn/1", "format: emdyn/1\nname: " + "a" * 241, 1)))
    assert issue.field == "name" and issue.message.startswith("name is 241 characters long; at most 64")


@pytest.mark.parametrize("path, what", [(SPECS / "robot3_min_time.yaml", "an optimal-input task (run `emdyn optimize`"),
                                        (CATALOG / "be343j.yaml", "a motor catalogue entry")])
def test_a_task_or_motor_file_given_as_a_spec_says_what_it_is(path, what):
    with pytest.raises(SpecError) as info:
        emdyn.load(path)
    assert len(info.value.issues) == 1 and f"this file is {what}" in str(info.value)


def _mutated(tmp_path, spec: str, path: tuple, value):
    """``specs/<spec>.yaml`` with the node at ``path`` replaced by ``value``."""
    import yaml

    data = yaml.safe_load((SPECS / f"{spec}.yaml").read_text())
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    out = tmp_path / f"{spec}.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


@pytest.mark.parametrize("spec, path, value, message", [
    ("robot3", ("format",), [], "format: not an emdyn model spec: a spec starts with 'format: emdyn/1'"),
    ("pendulum", ("bodies", "rod", "markers"), 5, "bodies.rod.markers: expected a mapping of marker name"),
    ("pendulum", ("bodies", "rod", "markers"), "bob", "bodies.rod.markers: expected a mapping of marker name"),
    ("robot3", ("motors", "m1", "catalog"), "x" * 300, "catalog entry name is 300 characters long; at most 64"),
    ("robot3", ("bodies", "link2", "shape", "size", 1), 1e308, "bodies.link2.shape.size[1]: 1e+308 is beyond any "
                                                              "mechanism (|value| <= 1e+50 m)"),
    ("pendulum", ("joints", "pivot", "axis", 1), 1e308, "joints.pivot.axis[1]: 1e+308 is beyond any mechanism "
                                                        "(|value| <= 1e+50)"),
    ("antenna", ("bodies", "panel1", "flexible", "mass"), 0, "bodies.panel1.flexible.mass: must be > 0, got 0"),
    ("antenna", ("bodies", "panel1", "flexible", "length"), 0, "bodies.panel1.flexible.length: must be > 0"),
    ("antenna", ("bodies", "panel1", "markers"), [], "bodies.panel1.markers: expected a mapping of marker name"),
])
def test_fuzzed_fields_are_spec_errors(tmp_path, spec, path, value, message):
    """Values a fuzzer of the loader found to give tracebacks (unhashable format, markers
    that are no mapping, a catalogue name too long for a file name, 1e308 overflowing an
    inertia, a zero beam mass or length reaching the beam's expansion) or to pass silently
    (markers: [] on a flexible body), each now one located SpecError."""
    with pytest.raises(SpecError) as info:
        emdyn.load(_mutated(tmp_path, spec, path, value))
    assert message in str(info.value), str(info.value)
    assert all(i.line for i in info.value.issues if i.field)  # every issue located


def test_an_empty_file_and_an_invalid_shape_are_one_issue_each(write_spec):
    """An empty spec was five issues (three missing fields, no body, no joint); a body with
    a shape of an unknown type also got "give 'inertia' or a 'shape'"."""
    with pytest.raises(SpecError) as info:
        emdyn.load(write_spec("# nothing yet\n"))
    assert len(info.value.issues) == 1 and "the file is empty; a spec has 'format: emdyn/1'" in str(info.value)
    with pytest.raises(SpecError) as info:
        emdyn.load(write_spec(GOOD.replace("type: box", "type: cube")))
    assert len(info.value.issues) == 1 and "shape.type: 'cube' is not valid" in str(info.value)


def test_an_invalid_command_or_a_missing_input_is_said_once(write_spec):
    """The input was then also checked as a voltage ('500 N*mm' ... expected voltage), and
    a missing input was reported twice."""
    with pytest.raises(SpecError) as info:
        emdyn.load(write_spec(GOOD.replace("    driver: voltage\n", "    driver: voltage\n    command: torq\n")
                              .replace("input: 12 V", "input: 500 N*mm")))
    assert [i.field for i in info.value.issues] == ["motors.m1.command"], str(info.value)
    with pytest.raises(SpecError) as info:
        emdyn.load(write_spec(GOOD.replace("    input: 12 V\n", "")))
    assert [i.message for i in info.value.issues] == ["missing required field 'input'"], str(info.value)


def test_a_gear_on_a_prismatic_joint_is_in_rad_per_metre(write_spec, capsys):
    """A screw of lead 10 mm: 628.3 rad/m; a length is refused, and --set takes rad/m."""
    from emdyn.cli.main import main

    text = """
        format: emdyn/1
        gravity: [0, 0, 0]
        bodies: {cart: {mass: 2 kg, inertia: {xx: 1, yy: 1, zz: 1}}}
        joints: {slide: {type: prismatic, parent: world, child: cart, axis: [1, 0, 0]}}
        motors:
          m1: {catalog: be343j, joint: slide, gear: GEAR, driver: voltage, input: 5 V}
        """
    model = emdyn.load(write_spec(text.replace("GEAR", "628.3 rad/m")))
    assert model.spec.motors[0].gear == 628.3
    assert model.parameters.entries[model.parameters.index("motors.m1.gear")].unit == "rad/m"
    with pytest.raises(SpecError, match=r"motors\.m1\.gear: '10 mm' has dimension .*expected linear gear ratio"):
        emdyn.load(write_spec(text.replace("GEAR", "10 mm")))
    spec = write_spec(text.replace("GEAR", "628.3"))
    assert main(["simulate", str(spec), "--t-end", "0.01", "--set", "m1.gear=300 rad/m",
                 "--out", str(spec.with_suffix(".csv"))]) == 0
    assert main(["simulate", str(spec), "--t-end", "0.01", "--set", "m1.gear=300 m"]) == 2
    assert "--set m1.gear=300 m: '300 m' has dimension" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["a,b", "a\nb", "", "1", "-tip", "tip x", "tip*/", "spitze\u00e4"])
def test_a_marker_name_must_be_a_name(tmp_path, name):
    """Marker names become output names and CSV columns ('<marker>.x'): 'a,b' gave a
    header of 22 columns over 19 of data, a newline split the header line (fuzzer)."""
    with pytest.raises(SpecError) as info:
        emdyn.load(_mutated(tmp_path, "pendulum", ("bodies", "rod", "markers"), {name: [0.0, -0.5, 0.0]}))
    assert len(info.value.issues) == 1
    issue = info.value.issues[0]
    assert issue.field.startswith("bodies.rod.markers") and issue.line, issue
    assert f"marker name {name!r} must start with an ASCII letter or '_' and hold only ASCII letters, digits, " \
        "'_', '-', '.' and '/'" in issue.message


@pytest.mark.parametrize("text, message", [
    ("a0: &a0 [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n"
     + "".join(f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]\n" for i in range(1, 7)) + "bodies: *a6\n",
     "the document has more than 1000000 values, each use of an alias counted; a spec is far smaller"),
    ("format: emdyn/1\nbodies: &a {b: *a}\n", "bodies.b: this alias refers to a value that contains it (a cycle)"),
])
def test_yaml_aliases_cannot_blow_up_or_loop(write_spec, text, message):
    """Aliases expand where they are used: 369 bytes nested six deep took 86 s and 4.7 GB
    to load, a self-reference was a RecursionError (fuzzer). Both are one SpecError now."""
    with pytest.raises(SpecError) as info:
        emdyn.load(write_spec(text))
    assert message in str(info.value)


def test_yaml_aliases_still_share_values(write_spec):
    spec = write_spec(GOOD.replace("    gear: 50\n", "    gear: &g 50\n    bus_voltage: *g\n"))
    motor = load_spec(spec).motors[0]
    assert motor.gear == 50 and motor.bus_voltage == 50


@pytest.mark.parametrize("content, message", [
    ("t,v\n", "has no data rows"),
    ("0,1\n1,nan\n", "line 2: cell 2 is not a decimal number"),
    ("0,1\n1,2,3\n", "line 2: expected two numbers (t [s], value [SI]), got 3 cells"),
    ("0,1\n1\n", "line 2: expected two numbers"),
    ("t,v\n0,1\n1,1e60\n", "line 3: 1, 1e60 must be finite numbers within 1e+50"),
    ("0,1\n1,x\n", "line 2: cell 2 is not a decimal number"),
    (b"0,1\n1,\xff\n", "line 2: not UTF-8 text"),
    # a first row that is neither a header of names nor numbers is an error, not a header
    ("0x1,1\n2,2\n", "line 1: cell 1 is not a decimal number"),
    ("t,v\n1_0,1\n", "line 2: cell 1 is not a decimal number"),  # not Python's 10
    # what is not a table is not quoted back (a wrong path could name any file)
    ("root:x:0:0:root:/root:/bin/bash\n", "line 1: expected two numbers (t [s], value [SI]), got 1 cells"),
])
def test_a_table_file_is_checked_like_an_inline_table(write_spec, tmp_path, content, message):
    """A NaN or an empty table file gave a traceback from the signal, a non-UTF-8 one a
    UnicodeDecodeError, an extra column was ignored and 1e60 passed (fuzzer); a bad first
    row was taken for a header (0x1,1 loaded as one row), 1_0 read as 10, and a line of a
    file that is no table was quoted in the error."""
    table = tmp_path / "vin.csv"
    (table.write_bytes if isinstance(content, bytes) else table.write_text)(content)
    spec = write_spec(GOOD.replace("input: 12 V", "input: {type: table, csv: vin.csv}"))
    issue = one_issue(spec)
    assert issue.field == "motors.m1.input.csv" and issue.line == line_of(spec, "csv: vin.csv"), issue
    assert message in issue.message, issue.message


def test_a_table_file_that_is_no_file_is_refused(write_spec, tmp_path):
    spec = write_spec(GOOD.replace("input: 12 V", "input: {type: table, csv: /dev/zero}"))
    assert "'/dev/zero' is not a file" in one_issue(spec).message  # was read without end
    (tmp_path / "ok.csv").write_text("# t [s], V\nt,v\n0,1\n\n1,2\n")
    spec = write_spec(GOOD.replace("input: 12 V", "input: {type: table, csv: ok.csv}"))
    table = load_spec(spec).motors[0].input
    assert table.times == (0.0, 1.0) and table.values == (1.0, 2.0)
    # a byte-order mark (a spreadsheet's "CSV UTF-8") made the first row a header: t = 0 lost
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf0,1\n1,2\n")
    spec = write_spec(GOOD.replace("input: 12 V", "input: {type: table, csv: bom.csv}"))
    table = load_spec(spec).motors[0].input
    assert table.times == (0.0, 1.0) and table.values == (1.0, 2.0)


@pytest.mark.parametrize("expression, value", [("sqrt(-1)", "nan"), ("0/0", "nan"), ("1e308*1e308", "inf"),
                                               ("1/t", "inf")])
def test_an_input_that_is_not_finite_at_the_start_is_refused(write_spec, expression, value):
    """sqrt(-1) passed `emdyn check` and failed the run as a residual failure that named no
    input (fuzzer)."""
    spec = write_spec(GOOD.replace("input: 12 V", f'input: "{expression}"'))
    issue = one_issue(spec)
    assert issue.field == "motors.m1.input" and f"the input is {value} at t = 0 s; it must be a finite" \
        in issue.message, issue


# -- YAML 1.1's plain-scalar rules, units with angles, encodings (a review's findings) ------
@pytest.mark.parametrize("text, value", [("50:1", None), ("050", 50.0), ("5e1", 50.0)])
def test_yaml_numbers_are_read_as_yaml_1_2_reads_them(write_spec, text, value):
    """PyYAML's YAML 1.1 rules read ``gear: 50:1`` as the base-60 number 3001 and ``050``
    as the octal 40: a silently wrong gear. Now ``50:1`` is text the field refuses, ``050``
    is fifty, and ``5e1`` a number (YAML 1.1 wanted ``5.0e1``)."""
    path = write_spec(GOOD.replace("gear: 50", f"gear: {text}"))
    if value is None:
        issue = one_issue(path)
        assert (issue.line, issue.field) == (line_of(path, "gear:"), "motors.m1.gear")
        assert issue.message == "'50:1' is not '<number> <unit>' (e.g. '15.09 mH')"
    else:
        assert load_spec(path).motors[0].gear == value


def test_yaml_1_1_booleans_are_names(write_spec):
    """``no`` and ``on`` are text, as in YAML 1.2: the message names what was written."""
    issue = one_issue(write_spec(GOOD.replace("parent: world", "parent: no")))
    assert issue.field == "joints.j1.parent" and issue.message.startswith("unknown body 'no'")


@pytest.mark.parametrize("text, hertz", [("30 rpm", 0.5), ("1 cycle/s", 1.0), ("3.14159265358979 rad/s", 0.5),
                                         ("0.5 Hz", 0.5), ("2 kHz", 2000.0)])
def test_an_angle_per_time_as_a_frequency_counts_cycles(write_spec, text, hertz):
    """pint counts radians as dimensionless, so it made 30 rpm 3.14 Hz: a sine input 2 pi
    too fast. A cycle is 2 pi rad."""
    spec = load_spec(write_spec(GOOD.replace("input: 12 V",
                                             f"input: {{type: sine, amplitude: 1 V, frequency: {text}}}")))
    assert spec.motors[0].input.frequency == pytest.approx(hertz, rel=1e-12)


@pytest.mark.parametrize("field, old, new, message", [
    ("joints.j1.q0", "axis: [0, 0, 1]", "axis: [0, 0, 1]\n    q0: 10 deg^2",
     "'10 deg^2' has angle^2 in it; expected angle in rad"),
    ("joints.j1.qd0", "axis: [0, 0, 1]", "axis: [0, 0, 1]\n    qd0: 2 kHz",
     "'2 kHz': Hz counts cycles, and angular velocity is in rad/s: write the unit with rad (1 Hz is 2 pi rad/s)"),
    ("motors.m1.gear", "gear: 50", "gear: 50 deg", "'50 deg' has angle^1 in it; expected dimensionless ratio "
     "in dimensionless"),
])
def test_angles_are_not_dimensionless_where_it_matters(write_spec, field, old, new, message):
    """pint counts radians as dimensionless: it took 10 deg^2 as an angle, 2 kHz as 2000 rad/s."""
    issue = one_issue(write_spec(GOOD.replace(old, new)))
    assert (issue.field, issue.message) == (field, message)


@pytest.mark.parametrize("unit, message", [
    ("V/(rad/s", "malformed unit 'V/(rad/s' (a '(' is not closed)"),
    ("m^0", "'2 m^0' has dimension dimensionless; expected mass in kg or a compatible unit"),
    ("kgg", "unknown unit 'kgg'; did you mean 'kg'?"), ("KG", "unknown unit 'KG'; did you mean 'kg'?"),
    # pint evaluated a unit's numbers: 'V/0' divided by zero, a tower of powers of 1 never ended
    ("kg/0", "malformed unit 'kg/0' (unexpected '0')"),
    ("kg*1^400^400^400", "malformed unit 'kg*1^400^400^400' (unexpected '1')"),
    ("kg^2^2", "malformed unit 'kg^2^2' (a power of a power: write one exponent)"),
    ("kg^400", "the unit 'kg^400' has the power 400; at most 12"),
    ("kg" + "*kg" * 40, f"the unit '{('kg' + '*kg' * 40)[:40]}...' is 122 characters long; at most 100"),
])
def test_malformed_and_misspelled_units(write_spec, unit, message):
    """A unit is read by emdyn's own small grammar (pint only names the units): malformed text
    is named, an unknown name gets the nearest common unit, and no text makes pint evaluate
    numbers (a division by zero, an unbounded power)."""
    issue = one_issue(write_spec(GOOD.replace("mass: 2 kg", f"mass: 2 {unit}")))
    assert issue.field == "bodies.arm.mass" and issue.message == message


def test_greek_mu_is_the_micro_prefix(write_spec):
    spec = load_spec(write_spec(GOOD.replace("gear: 50", "gear: 50\n    La: 15090 \u03bcH")))
    assert spec.motors[0].La == pytest.approx(15090e-6)


def test_a_quoted_plain_number_input_is_a_constant(write_spec):
    """'12' is SI, as 12 is (a review of this change found it refused as 'a torque')."""
    assert load_spec(write_spec(GOOD.replace("input: 12 V", "input: '12'"))).motors[0].input.value == 12.0


@pytest.mark.parametrize("text, message", [
    ("1e60 V", "'1e60 V' is beyond any mechanism (|value| <= 1e+50 V)"),
    ("20 A", "'20 A' has dimension [current]; expected voltage in V or a compatible unit"),
    ("500 N*mm", "'500 N*mm' is a torque, and this motor's command is a voltage: set `command: torque` to give "
     "the input as a torque"),
])
def test_an_input_written_as_a_quantity_is_checked_as_one(write_spec, text, message):
    """A number with a unit is a constant input, with the checks of any quantity; it used to
    skip them (1e60 V loaded) or be parsed again as an expression (a syntax error)."""
    issue = one_issue(write_spec(GOOD.replace("input: 12 V", f"input: {text}")))
    assert (issue.field, issue.message) == ("motors.m1.input", message)


def test_a_file_that_is_not_utf8_or_has_control_characters(tmp_path):
    latin1 = tmp_path / "latin1.yaml"
    latin1.write_bytes(GOOD.replace("gravity:", "# 10\xb0\ngravity:").encode("latin-1"))
    issue = one_issue(latin1)
    assert (issue.line, issue.field) == (3, "<file>")
    assert issue.message == "not UTF-8 text: byte 0xb0 at column 5 (save the file as UTF-8)"
    nul = tmp_path / "nul.yaml"
    nul.write_text(GOOD.replace("    mass: 2 kg", "    mass: 2 kg\x00"))
    issue = one_issue(nul)
    assert issue.line == 6 and "character #x0000 is not allowed" in issue.message


def test_yaml_nested_too_deeply_for_the_parser(write_spec):
    issue = one_issue(write_spec(GOOD + "description: " + "[" * 400 + "]" * 400 + "\n"))
    assert "nested too deeply" in issue.message


@pytest.mark.parametrize("what, entry", [
    ("a motor", ("    joint: j1\n    gear: 20", "    joint: j4\n    gear: 20")),
    ("a spring_damper", (None, "\nforce_elements:\n  s1: {type: spring_damper, joint: j4, stiffness: 1}\n")),
])
def test_nothing_drives_or_springs_a_cut_joint(tmp_path, what, entry):
    """A cut joint closes a loop and has no coordinate: this was a StopIteration."""
    old, new = entry
    text = (SPECS / "fourbar.yaml").read_text()
    text = text.replace(old, new, 1) if old else text + new
    (tmp_path / "motors").symlink_to(CATALOG)
    path = tmp_path / "fourbar.yaml"
    path.write_text(text)
    issue = one_issue(path)
    assert issue.message == (f"'j4' is a cut joint (`cut: true`: the closure of a loop, with no coordinate of its "
                             f"own), so {what} cannot act on it; revolute and prismatic joints: ['j1', 'j2', 'j3']")


def test_free_joint_start_values_have_their_own_units(write_spec):
    """A free joint's q0 is positions then a quaternion, qd0 body rates then velocities:
    '100 mm' was refused as 'expected dimensionless ratio' and '10 deg' taken as 0.17 m."""
    free = GOOD.replace("type: revolute", "type: free").replace(
        "    axis: [0, 0, 1]\n", "    q0: [100 mm, 0, 0, 1e-200, 0, 0, 0]\n    qd0: [0, 0, 60 rpm, 0.1 m/s, 0, 0]\n")
    free = free[:free.index("motors:")]
    spec = load_spec(write_spec(free))
    joint = spec.joints[0]
    assert joint.q0 == pytest.approx((0.1, 0, 0, 1, 0, 0, 0)) and joint.qd0 == pytest.approx((0, 0, 6.283185, 0.1, 0,
                                                                                              0))
    issue = one_issue(write_spec(free.replace("100 mm", "10 deg")))
    assert issue.field == "joints.j1.q0[0]" and "expected length in m" in issue.message


@pytest.mark.parametrize("nu", [-1, 0.6])
def test_poisson_ratio_range(write_spec, nu):
    flexible = GOOD.replace("    mass: 2 kg\n    shape: {type: box, size: [0.4, 0.05, 0.05], center: [0.2, 0, 0]}\n",
                            "    flexible: {length: 0.5 m, width: 50 mm, thickness: 5 mm, mass: 1 kg, elements: 3, "
                            f"first_frequency: 4 Hz, poisson: {nu}}}\n")
    issue = one_issue(write_spec(flexible))
    assert issue.field == "bodies.arm.flexible.poisson"
    assert issue.message == f"Poisson's ratio must lie in (-1, 0.5], got {nu:g}"


def test_a_name_taken_from_the_file_name_says_so(tmp_path):
    path = tmp_path / "my-robot.yaml"
    path.write_text(GOOD)
    issue = one_issue(path)
    assert issue.field == "name" and issue.message.endswith(
        "(without a `name:` field the model is named after the file, 'my-robot.yaml': add `name: ...`)")


def test_flexible_elements_are_bounded(write_spec):
    """The expansion's cost grows as n^3: 1000 elements would hang `emdyn check` for hours."""
    spec = GOOD.replace("    mass: 2 kg\n    shape: {type: box, size: [0.4, 0.05, 0.05], center: [0.2, 0, 0]}\n",
                        "    flexible: {length: 0.5 m, width: 50 mm, thickness: 5 mm, mass: 1 kg, elements: 1000, "
                        "first_frequency: 4 Hz}\n")
    issue = one_issue(write_spec(spec))
    assert (issue.field, issue.message) == ("bodies.arm.flexible.elements",
                                            "elements must be a whole number in [1, 100], got 1000")


def test_a_broken_catalogue_entry_does_not_hide_the_specs_own_problems(tmp_path):
    (tmp_path / "motors").mkdir()
    (tmp_path / "motors" / "broken.yaml").write_text("format: emdyn-motor/1\nRaa: 1\n")
    (tmp_path / "motors" / "adir.yaml").mkdir()  # a folder named like an entry is no entry
    spec = GOOD.replace("catalog: be343j", "catalog: broken").replace("gear: 50", "gear: 0")
    spec += "  m2:\n    catalog: adir\n    joint: j1\n    gear: 5\n    driver: voltage\n    input: 1 V\n"
    path = tmp_path / "spec.yaml"
    path.write_text(spec)
    messages = {(i.file.rsplit("/", 1)[-1], i.field): i.message for i in issues_of(path)}
    assert messages[("spec.yaml", "motors.m1.gear")].startswith("must be non-zero")
    assert messages[("broken.yaml", "Raa")].startswith("unknown field 'Raa'; did you mean 'Ra'?")
    assert messages[("spec.yaml", "motors.m2.catalog")].startswith("no motor catalogue entry 'adir'")
    assert "did you mean 'adir'" not in messages[("spec.yaml", "motors.m2.catalog")]


def test_a_torque_command_on_a_prismatic_joint_is_a_force(write_spec):
    """The gear is in rad/m there and the motor's "torque" outputs are forces in N, but the
    input was checked as a torque: '1 N' was refused and '1 N*m' taken as 1 N."""
    slider = GOOD.replace("type: revolute", "type: prismatic").replace("gear: 50",
                                                                       "gear: 628.3 rad/m\n    command: torque")
    spec = load_spec(write_spec(slider.replace("input: 12 V", "input: 2 N")))
    assert spec.motors[0].input.value == 2.0
    issue = one_issue(write_spec(slider.replace("input: 12 V", "input: 2 N*m")))
    assert issue.field == "motors.m1.input" and "expected force in N" in issue.message


def test_check_names_a_cosine_input_as_the_spec_does(write_spec, capsys):
    from emdyn.cli.main import main

    spec = GOOD.replace("input: 12 V", "input: {type: cosine, amplitude: 1 V, frequency: 1 Hz}")
    assert main(["check", str(write_spec(spec))]) == 0
    assert "input cosine" in capsys.readouterr().out  # it said "input sine"


def test_a_misspelled_required_field_is_one_problem(write_spec):
    """'maas' was three: the unknown field, a missing 'mass' from the mapping check, and a
    missing mass from the quantity."""
    issue = one_issue(write_spec(GOOD.replace("mass: 2 kg", "maas: 2 kg")))
    assert issue.field == "bodies.arm.maas" and "did you mean 'mass'?" in issue.message
    issue = one_issue(write_spec(GOOD.replace("    mass: 2 kg\n", "")))
    assert (issue.field, issue.message) == ("bodies.arm", "missing required field 'mass'")


@pytest.mark.parametrize("value, message", [
    ("!!float fifty", "'fifty' cannot be read as a number (its tag 'float' says it is one)"),
    ("!!float ''", "'' cannot be read as a number"),
    ("!!float 0x10", "'0x10' cannot be read as a number"),
    ("!!bool maybe", "'maybe' cannot be read as true or false"),
    ("!!timestamp fifty", "unsupported YAML tag 'tag:yaml.org,2002:timestamp'"),
    ("!!timestamp 2001-13-45", "unsupported YAML tag 'tag:yaml.org,2002:timestamp'"),
    ("!!binary eA==", "unsupported YAML tag 'tag:yaml.org,2002:binary'"),
    ("9" * 400, "is beyond the range of numbers"),
    ("1e400", "'1e400' is beyond the range of numbers"),
    ("0.468 V/0", "malformed unit 'V/0' (unexpected '0')"),
])
def test_wrong_tags_huge_numbers_and_zero_divisions_are_spec_errors(write_spec, value, message):
    """PyYAML's constructors raised ValueError, IndexError or AttributeError on a tag that
    cannot read its text, a 400-digit integer overflowed float(), and pint divided 'V/0'
    by zero: each is one located issue of the field."""
    issue = one_issue(write_spec(GOOD.replace("gear: 50", f"gear: {value}")))
    assert issue.field == "motors.m1.gear" and issue.line, issue
    assert message in issue.message, issue.message


@pytest.mark.parametrize("char", ["\u2028", "\u2029", "\u0085"])
def test_a_line_break_editors_do_not_show_is_refused(write_spec, char):
    """PyYAML breaks lines at U+2028, U+2029 and U+0085: a field hidden after one in a
    comment was applied although grep and editors show one commented line."""
    path = write_spec(GOOD.replace("axis: [0, 0, 1]", f"axis: [0, 0, 1]   # old: qd0 was{char}    qd0: 5 rad/s"))
    issue = one_issue(path)
    assert issue.line == line_of(path, "# old: qd0 was") and "YAML reads it as a line break" in issue.message


def test_a_spec_file_is_bounded_and_regular(tmp_path, write_spec):
    """/dev/zero was read until memory ran out; 16 MB of inline table took 108 s and 1.9 GB
    and then blamed aliases. Devices and files over 2 MiB are refused before parsing."""
    from emdyn.spec.yaml_source import MAX_FILE_BYTES

    with pytest.raises(SpecError, match="not a regular file"):
        load_spec("/dev/zero")
    fifo = tmp_path / "pipe.yaml"  # opened without blocking: a FIFO with no writer hung the open
    os.mkfifo(fifo)
    with pytest.raises(SpecError, match="not a regular file"):
        load_spec(fifo)
    big = write_spec(GOOD + "# " + "x" * MAX_FILE_BYTES + "\n")
    with pytest.raises(SpecError, match=r"larger than 2 MiB; a spec is far smaller \(a long table"):
        load_spec(big)


def test_relative_files_stay_in_the_spec_folder_and_foreign_files_are_not_quoted(tmp_path, write_spec):
    """A table CSV or a task's spec named with ../ out of the folder is refused (as catalogue
    names are plain names); a file that is no spec (a task naming /etc/passwd) is refused by
    its missing format, quoting none of its lines."""
    spec = write_spec(GOOD.replace("input: 12 V", "input: {type: table, csv: ../../vin.csv}"))
    issue = one_issue(spec)
    assert issue.field == "motors.m1.input.csv" and "leaves the folder of spec.yaml" in issue.message
    secret = tmp_path / "secret.yaml"
    secret.write_text("root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n")
    with pytest.raises(SpecError) as info:
        load_spec(secret)
    assert len(info.value.issues) == 1 and "root" not in str(info.value).replace(str(tmp_path), "")
    assert "not an emdyn model spec: a spec starts with 'format: emdyn/1'" in str(info.value)
    task = tmp_path / "sub" / "task.yaml"
    task.parent.mkdir()
    task.write_text("format: emdyn-task/1\nspec: ../secret.yaml\noptimize: {horizon: 1 s}\n")
    from emdyn.optimization import load_task

    with pytest.raises(SpecError, match="'../secret.yaml' leaves the folder of task.yaml"):
        load_task(task)
