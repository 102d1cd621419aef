"""atom_previz.ros.params: the one table of the sim node's parameters, and what must agree with it
(config/sim.yaml, docs/node.md, the `sim` command's flags). No ROS needed."""
from __future__ import annotations

import argparse
import math

import pytest
import yaml

from atom_previz.commands import sim
from atom_previz.engine import INTEGRATORS
from atom_previz.ros import params
from atom_previz.ros.params import PARAMETERS, ParamError, check, validate

from ros_helpers import ROOT


def test_sim_yaml_holds_the_table_defaults_in_table_order():
    path = params.find_sim_yaml()
    assert path is not None and path.name == "sim.yaml"
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    assert list(values) == [p.name for p in PARAMETERS]
    assert values == {p.name: p.default for p in PARAMETERS}
    for p in PARAMETERS:
        assert type(values[p.name]) is p.type, p.name  # 0.0, not 0: the yaml file keeps the type
        assert check(p.name, p.default) is None, p.name
    assert params.load_defaults() == params.DEFAULTS


def test_docs_node_md_holds_the_generated_table():
    text = (ROOT / "docs" / "node.md").read_text()
    # after changing the table: python -c "from atom_previz.ros import params; print(params.markdown_table())"
    assert params.markdown_table() in text


def _parser():
    p = argparse.ArgumentParser()
    sim.add_arguments(p)
    return p


def test_every_parameter_has_a_flag_that_sets_it():
    parser = _parser()
    assert sim.overrides(parser.parse_args([])) == {}
    samples = {float: ("2.5", 2.5), int: ("7", 7), str: ("x", "x")}
    for p in PARAMETERS:
        if p.name == "scene":
            argv, want = ["some_scene"], "some_scene"
        elif p.type is bool:
            argv, want = [p.flag], not p.default
        else:
            text, want = samples[p.type]
            argv = [p.flag, text]
        assert sim.overrides(parser.parse_args(argv)) == {p.name: want}, p.name
        for alias in p.flags:
            assert sim.overrides(parser.parse_args([alias, "2.5"])) == {p.name: 2.5}
    dests = {a.dest for a in parser._actions} - {"help", "ros_args"}
    assert dests == set(params.NAMES)  # no flag without a parameter
    # the spellings the docs and users know
    assert parser.parse_args(["--rtf", "0.5", "--no-markers", "--no-cloud", "--bonds"]).real_time_factor == 0.5


@pytest.mark.parametrize("name, value, words", [
    ("real_time_factor", -2.0, "parameter real_time_factor: must be >= 0, got -2.0"),
    ("real_time_factor", 2e6, "must be <= 1e+06"),
    ("publish_rate", 0.0, "parameter publish_rate: must be > 0"),
    ("publish_rate", 1001, "must be <= 1000"),
    ("record_rate", 0, "must be > 0"),
    ("dt", math.nan, "must be finite"),
    ("dt", "0.1", "must be a number"),
    ("max_force", True, "must be a number"),
    ("markers", 1, "must be true or false"),
    ("frame_id", "", "parameter frame_id: must not be empty"),
    ("scene", "", "parameter scene: must name a scene file"),
    ("scene", 3, "must be a string"),
    ("integrator", "leapfrog", "'leapfrog' is not one of"),
    ("no_such", 1, "unknown parameter no_such"),
])
def test_check_names_the_parameter_and_the_fault(name, value, words):
    error = check(name, value)
    assert error is not None and words in error and "\n" not in error
    with pytest.raises(ParamError, match="parameter"):
        validate(name, value)


def test_good_values_pass_and_numbers_become_floats():
    for name in INTEGRATORS + ("",):
        assert check("integrator", name) is None
    assert validate("dt", 1) == 1.0 and type(validate("dt", 1)) is float
    assert validate("publish_rate", 1000) == 1000.0
    assert validate("real_time_factor", 0) == 0.0
    assert validate("record", "") == "" and validate("paused", True) is True


def test_only_the_documented_parameters_change_at_run_time():
    fixed = {p.name for p in PARAMETERS if not p.run_time}
    assert fixed == {"scene", "integrator", "dt", "record", "record_rate", "threads", "foxglove_port", "foxglove_host"}


def test_an_integer_parameter_checks_as_the_others():
    """The table takes integer parameters too (a port, say): whole numbers in their range only."""
    port = params.Param("port", int, 8765, "a TCP port", False, lo=1, hi=65535)
    assert port.check(8765) is None and port.range_text == "[1, 65535]" and port.flag == "--port"
    assert "must be an integer" in port.check(8765.0)
    assert "must be <= 65535" in port.check(70000)
    assert "must be a number" in port.check(True)
