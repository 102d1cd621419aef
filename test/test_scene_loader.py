"""The scene loader's fast layers (libyaml, json rows, array checks) read every file as the pure-Python path does."""
import json

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import assume
from hypothesis import strategies as st
from test_scene import BAD
from test_scene_fuzz import SCENES, SOURCES, mutated

from atom_previz.engine import SceneError, build_model, load_scene_text
from atom_previz.engine import scene as scene_mod
from atom_previz.engine import scene_yaml

PATHS = [(True, True), (True, False), (False, True)]  # (libyaml, rows) against (False, False), the reference

FIELDS = ("tau", "dt", "integrator", "steps", "x0", "v0", "bonds", "bond_rest", "bond_law", "damping", "gravity",
          "group", "group_index", "rule", "self_gap", "pairs", "max_speed", "skin", "skin_auto", "name", "description")


def assert_same_model(a, b):
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), f
        else:
            assert type(x) is type(y) and x == y, f
    assert a.components == b.components
    assert [(u.name, u.atoms.tolist()) for u in a.actuators] == [(u.name, u.atoms.tolist()) for u in b.actuators]


def outcome(text, c, rows, source="s.yaml"):
    try:
        return build_model(scene_mod.parse_scene_text(text, source, c=c, rows=rows), source)
    except SceneError as e:
        return str(e)


def assert_every_path_reads_as_the_reference(text, source="s.yaml"):
    """The fast paths give the reference's model, or its error line, word for word."""
    ref = outcome(text, False, False, source)
    for c, rows in PATHS:
        got = outcome(text, c, rows, source)
        if isinstance(ref, str):
            assert got == ref
        else:
            assert_same_model(got, ref)


def test_this_pyyaml_has_libyaml():
    assert scene_yaml.HAS_LIBYAML


def rows_scene(fmt=repr, n=40):
    rng = np.random.default_rng(3)
    x = np.arange(n)[:, None] * np.array([2.0, 0.0, 0.0]) + rng.normal(0, 0.1, (n, 3))
    v = rng.normal(0, 1e-3, (n, 3))
    pos = "\n".join(f"    - [{fmt(a)}, {fmt(b)}, {fmt(c)}]" for a, b, c in x.tolist())
    vel = "\n".join(f"    - [{fmt(a)}, {fmt(b)}, {fmt(c)}]" for a, b, c in v.tolist())
    bonds = "\n".join(f"  - [{i}, {i + 1}, {fmt(2.0 + 0.01 * i)}]" for i in range(n - 1))
    return f"atoms:\n  positions:\n{pos}\n  velocities:\n{vel}\nbonds:\n{bonds}\ncollisions: all\n"


ROW_CASES = {
    "repr": rows_scene(),
    "short": rows_scene(lambda f: f"{f:.4f}"),
    "exponent": rows_scene(lambda f: f"{f:.3e}"),  # 1.234e-05: a float; YAML 1.1 needs the point and the sign
    "no sign": rows_scene(lambda f: f"{f:.3e}".replace("e-", "e")),  # 1.234e05: a string in YAML 1.1
    "no point": rows_scene(lambda f: f"{f:.0e}"),  # 1e-05: a string too
    "ints": rows_scene(lambda f: str(int(round(f * 10)))),
    # uppercase exponents as YAML 1.1 reads them: 1.5E+05 a float, 1.5E5 and 1E-05 strings
    "upper exponent": rows_scene(lambda f: f"{f:.3E}"),
    "upper no sign": rows_scene(lambda f: f"{f:.1E}".replace("E-", "E").replace("E+", "E")),
    "upper plus": rows_scene(lambda f: f"{abs(f) + 1e5:.1E}"),
    "upper no point": rows_scene(lambda f: f"{f:.0E}"),
    "plus exponent": rows_scene(lambda f: f"{-abs(f) * 10:.1e}".replace("e+0", "e+")),
    "fixed exponents": rows_scene().replace("[0, 1,", "[1.5E5, 1.5E+05,").replace(", 2,", ", 1E-05,")
                       .replace("[1, 2,", "[-0.5e+1, 2,"),
    "leading zero": rows_scene().replace("[0, 1,", "[00, 1,"),
    "literal block": "description: |\n" + "".join(f"  - [{i}, 0, 0]\n" for i in range(12))
                     + "atoms: {positions: [[0, 0, 0]]}\n",
    "plain continuation": "description: rows\n" + "".join(f"  - [{i}, 0, 0]\n" for i in range(12))
                          + "atoms: {positions: [[0, 0, 0]]}\n",
    "more indented after": rows_scene().replace("collisions: all\n", "      x: 1\ncollisions: all\n"),
    "comment and blank after": rows_scene().replace("bonds:\n", "  # a comment\n\nbonds:\n"),
    "no final newline": rows_scene().replace("collisions: all\n", "").rstrip("\n"),
    "in flow": "atoms: {positions: [\n" + "".join(f"    - [{i}, 0, 0]\n" for i in range(12)) + "]}\n",
    "alias": rows_scene().replace("  positions:\n", "  positions: &p\n").split("  velocities:")[0]
             + "  velocities: *p\n",
    "duplicate key after": rows_scene() + "collisions: all\n",
    "top-level list": "".join(f"- [{i}, 0, 0]\n" for i in range(12)),
    # scenes written by programs: json.dump (JSON is YAML) and yaml.safe_dump's block rows (- - 0.0)
    "json": json.dumps(yaml.safe_load(rows_scene())),
    "json with exponents": json.dumps(yaml.safe_load(rows_scene(lambda f: f"{f:.3e}"))),  # 1.234e-05: floats
    "json unsigned exponents": json.dumps({"atoms": {"positions": [[1e5, 0.0, 0.0], [0.0, 1.5e-7, 3.0]]}}),
    "json duplicate key": '{"atoms": {"positions": [[0, 0, 0]]}, "tau": 0.01, "tau": 0.02}',
    "json nan": '{"atoms": {"positions": [[NaN, 0, 0]]}}',
    "json escapes": '{"name": "a\\/b\\u00e9\\ud83d\\ude00", "atoms": {"positions": [[0, 0, 0]]}}',
    "json tab": '{"atoms":\t{"positions": [[0, 0, 0]]}}',
    "json top-level list": json.dumps([[0, 0, 0]] * 10),
    "block rows": yaml.safe_dump(yaml.safe_load(rows_scene())),
    "block rows exponents": yaml.safe_dump(yaml.safe_load(rows_scene(lambda f: f"{f:.3e}"))),
    "block rows then deeper": yaml.safe_dump(yaml.safe_load(rows_scene())).replace("collisions: all\n",
                                                                                   "    x: 1\ncollisions: all\n"),
}


@pytest.mark.parametrize("c,rows", PATHS)
@pytest.mark.parametrize("case", sorted(ROW_CASES))
def test_fast_paths_read_tricky_row_files_as_the_reference(case, c, rows):
    ref = outcome(ROW_CASES[case], False, False)
    got = outcome(ROW_CASES[case], c, rows)
    if isinstance(ref, str):
        assert got == ref
    else:
        assert_same_model(got, ref)


def test_rows_layer_takes_the_big_runs():
    text = ROW_CASES["repr"]
    replaced, rows = scene_yaml._replace_rows(text)
    assert len(rows) == 3 and replaced.count("\n") == text.count("\n")  # lines (and error marks) keep their place
    assert len(scene_yaml._replace_rows(ROW_CASES["no sign"])[1]) == 1  # only the bonds: 5.0e-02 kept its sign


@pytest.mark.parametrize("c,rows", PATHS)
@pytest.mark.parametrize("text,expected", BAD)
def test_bad_scenes_give_the_same_line_on_every_path(text, expected, c, rows):
    ref = outcome(text, False, False)
    assert isinstance(ref, str) and expected in ref
    assert outcome(text, c, rows) == ref


@pytest.mark.parametrize("c,rows", PATHS)
@pytest.mark.parametrize("name", sorted(SCENES))
def test_packaged_scenes_load_to_the_same_model_on_every_path(name, c, rows):
    ref = outcome(SCENES[name], False, False, SOURCES[name])
    assert not isinstance(ref, str), ref
    assert_same_model(outcome(SCENES[name], c, rows, SOURCES[name]), ref)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_scenes_read_the_same_on_every_path(case):
    name, text = case
    assert_every_path_reads_as_the_reference(text, SOURCES[name])


def test_array_checks_name_the_entry_the_old_loop_named():
    base = "atoms: {positions: [[0,0,0],[1,0,0],[2,0,0]]}\n"
    cases = [("bonds: [[0, 1, 1.0], [1, 2.5, 1.0]]\n", "bonds[1][1]: must be an integer, got 2.5"),
             ("bonds: [[0, 1, 1.0], [1, 1, 1.0]]\n", "bonds[1]: an atom cannot bond to itself (atom 1)"),
             ("bonds: [[0, 1, 1.0], [1, 2, true]]\n", "bonds[1][2]: must be a number, got a boolean"),
             ("bonds: [[0, 1, 1.0], [1, 2, 1e999]]\n", "bonds[1][2]: must be a number, got a string"),
             ("bonds: [[0, 1, 1.0], [1, 2, .inf]]\n", "bonds[1][2]: must be finite"),
             (f"bonds: [[0, 1, 1.0], [1, {10 ** 400}, 1.0]]\n", "bonds[1][1]: atom index"),
             (f"bonds: [[0, 1, {10 ** 400}]]\n", "bonds[0][2]: must be finite"),
             ("collisions: [[0, 1], [2, 2]]\n", "collisions[1]: an atom cannot collide with itself (atom 2)"),
             ("damping: [0.1, 0.2, 1.5]\n", "damping[2]: must be <= 1"),
             ("actuators: {a: [0, 3]}\n", "actuators.a[1]: atom index 3 out of range")]
    for extra, expected in cases:
        with pytest.raises(SceneError) as e:
            load_scene_text(base + extra, "s.yaml")
        assert f"s.yaml: {expected}" in str(e.value)
    m = load_scene_text(base + "bonds: [[0, 1.0, 1], [2, 1, 0.5]]\ndamping: [0, 1, 0.5]\nactuators: {a: [2, 0]}\n")
    assert m.bonds.tolist() == [[0, 1], [2, 1]] and m.bond_rest.tolist() == [1.0, 0.5]
    assert m.damping.tolist() == [0.0, 1.0, 0.5] and m.actuator("a").atoms.tolist() == [2, 0]


def test_a_huge_integer_coordinate_is_one_line():
    with pytest.raises(SceneError, match=r"s.yaml: atoms.positions\[0\]\[0\]: must be finite"):
        load_scene_text(f"atoms: {{positions: [[{10 ** 400}, 0, 0]]}}\n", "s.yaml")


def test_the_chain_in_yaml_loads_as_the_same_model_as_in_code():
    from atom_previz.bench.scenes import chain_model

    ref = chain_model(1000)
    data = {"name": ref.name, "description": ref.description, "tau": ref.tau, "dt": ref.dt, "steps": ref.steps,
            "bond_law": "linear", "damping": 0.5, "collisions": "all",
            "atoms": {"positions": ref.x0.tolist(), "velocities": ref.v0.tolist()},
            "bonds": [[i, k, r] for (i, k), r in zip(ref.bonds.tolist(), ref.bond_rest.tolist())]}
    text = yaml.safe_dump(data, default_flow_style=None, width=200)
    m = load_scene_text(text, "<bench chain>")
    assert_same_model(m, ref)


NUMBER_FORMATS = (repr, "{:.3e}", "{:.3E}", "{:.1E}", "{:.0e}", "{:.0E}", "{:+.2e}", "{:+.2E}", "{:.4f}", "{:.0f}")


@st.composite
def number_rows(draw):
    """A row scene whose every number takes a format of NUMBER_FORMATS, some with the exponent's sign dropped:
    numbers YAML 1.1 reads as floats, and look-alikes it reads as strings."""
    n = draw(st.integers(8, 14))
    values = draw(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=6 * n + n - 1, max_size=6 * n + n - 1))
    fmts = draw(st.lists(st.sampled_from(NUMBER_FORMATS), min_size=len(values), max_size=len(values)))
    unsigned = draw(st.lists(st.booleans(), min_size=len(values), max_size=len(values)))
    text = [(f(v) if callable(f) else f.format(v)) for f, v in zip(fmts, values)]
    text = [t.replace("e+", "e").replace("E-", "E") if u else t for t, u in zip(text, unsigned)]
    pos = "\n".join(f"    - [{', '.join(text[3 * i:3 * i + 3])}]" for i in range(n))
    vel = "\n".join(f"    - [{', '.join(text[3 * (n + i):3 * (n + i) + 3])}]" for i in range(n))
    rest = text[6 * n:]
    bonds = "\n".join(f"  - [{i}, {i + 1}, {rest[i]}]" for i in range(n - 1))
    return f"atoms:\n  positions:\n{pos}\n  velocities:\n{vel}\nbonds:\n{bonds}\ncollisions: all\n"


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(number_rows())
def test_rows_of_numbers_in_any_format_read_the_same_on_every_path(text):
    assert_every_path_reads_as_the_reference(text)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated(), st.sampled_from(["json", "block"]))
def test_mutated_scenes_written_by_programs_read_the_same_on_every_path(case, form):
    """The fuzzed scenes as json.dump and yaml.safe_dump (block style) write them."""
    name, text = case
    try:
        data = yaml.load(text, Loader=scene_yaml.UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
        text = json.dumps(data) if form == "json" else yaml.safe_dump(data)
    except (yaml.YAMLError, TypeError, ValueError, RecursionError):
        assume(False)
    assert_every_path_reads_as_the_reference(text, SOURCES[name])


@pytest.mark.parametrize("form", ["json", "block"])
def test_the_32k_chain_written_by_a_program_takes_the_fast_layers(form):
    """json.dump's one line and safe_dump's block rows are read by the json layer and the rows layer (not by
    the YAML parser, which takes seconds for this many numbers): the same model as the reference reads."""
    from atom_previz.bench.scenes import chain_model

    ref = chain_model(32768)
    data = {"tau": ref.tau, "bond_law": "linear", "damping": 0.5, "collisions": "all",
            "atoms": {"positions": ref.x0.tolist(), "velocities": ref.v0.tolist()},
            "bonds": [[i, k, r] for (i, k), r in zip(ref.bonds.tolist(), ref.bond_rest.tolist())]}
    # libyaml's emitter writes safe_dump's block style, in a tenth of the time
    text = json.dumps(data) if form == "json" else yaml.dump(data, Dumper=yaml.CSafeDumper)
    if form == "json":
        assert scene_yaml.json_scene(text) == data
    else:
        replaced, rows = scene_yaml._replace_rows(text)
        assert len(rows) == 3 and len(replaced) < 1000 + text.count("\n")
    m = load_scene_text(text, "s.yaml")
    assert m.n_atoms == 32768 and np.array_equal(m.x0, ref.x0) and np.array_equal(m.bond_rest, ref.bond_rest)
