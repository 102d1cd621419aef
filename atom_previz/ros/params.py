"""The `sim` node's parameters, each declared once: name, type, default, range, whether it can
change at run time, description. No rclpy here: the node declares from this table, the `sim`
command builds its flags from it, and tests check config/sim.yaml and docs/node.md against it.

`check(name, value)` is the validation itself (an error line or None), callable by anything that
sets a parameter (the node's on-set callback, the command line, a Foxglove Parameters panel).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from atom_previz.engine import INTEGRATORS

MAX_PUBLISH_RATE = 1000.0  # Hz: publish_rate's upper bound
MAX_RATE = 1e6  # upper bound of real_time_factor and record_rate


class ParamError(ValueError):
    """A bad parameter value (or defaults file): one line naming the parameter."""


@dataclass(frozen=True)
class Param:
    """One node parameter. Numbers lie in [lo, hi] (lo excluded when lo_open); strings are
    non-empty when `required`, and one of `choices` (or empty) when given."""

    name: str
    type: type  # str, float, int or bool
    default: object
    description: str
    run_time: bool  # changeable while the node runs (else read-only)
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    required: bool = False
    choices: tuple = ()
    flags: tuple = ()  # extra command-line spellings of this parameter's flag

    @property
    def flag(self) -> str:
        """The `sim` command's flag: --name-with-dashes; for a boolean the switch away from its default."""
        base = self.name.replace("_", "-")
        if self.type is bool:
            return f"--{base}" if self.default is False else f"--no-{base}"
        return f"--{base}"

    @property
    def range_text(self) -> str:
        """The accepted values in words."""
        if self.type is bool:
            return "true or false"
        if self.type in (float, int):
            if self.lo is not None and self.hi is not None:
                return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"
            if self.lo is not None:
                return f"{'>' if self.lo_open else '>='} {self.lo:g}"
            return "a number" if self.type is float else "an integer"
        if self.choices:
            return ", ".join(self.choices) + (" or empty" if not self.required else "")
        return "a non-empty string" if self.required else "a string"

    def check(self, value) -> str | None:
        """None if `value` is acceptable, else one line naming the parameter and what is wrong."""
        name = self.name
        if self.type in (float, int):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f"parameter {name}: must be a number, got {value!r}"
            if self.type is int and not isinstance(value, int):
                return f"parameter {name}: must be an integer, got {value!r}"
            v = float(value)
            if not math.isfinite(v):
                return f"parameter {name}: must be finite, got {value!r}"
            if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
                return f"parameter {name}: must be {'>' if self.lo_open else '>='} {self.lo:g}, got {value!r}"
            if self.hi is not None and v > self.hi:
                return f"parameter {name}: must be <= {self.hi:g}, got {value!r}"
            return None
        if self.type is bool:
            return None if isinstance(value, bool) else f"parameter {name}: must be true or false, got {value!r}"
        if not isinstance(value, str):
            return f"parameter {name}: must be a string, got {value!r}"
        if self.required and not value:
            if name == "scene":
                return "parameter scene: must name a scene file or packaged scene"
            return f"parameter {name}: must not be empty"
        if self.choices and value and value not in self.choices:
            return f"parameter {name}: {value!r} is not one of {', '.join(self.choices)} (or empty for the scene's)"
        return None


PARAMETERS = (
    Param("scene", str, "paper_4_6_nonrigid_strings", "a scene file or a packaged scene's name", False,
          required=True),
    Param("integrator", str, "", "the integrator; empty = the scene's", False, choices=INTEGRATORS),
    Param("dt", float, 0.0, "integration step (scene time units); 0 = the scene's", False, lo=0.0),
    Param("real_time_factor", float, 1.0, "simulation seconds per wall second; 0 = as fast as possible", True,
          lo=0.0, hi=MAX_RATE, flags=("--rtf",)),
    Param("publish_rate", float, 30.0, "Hz (wall time) of ~/markers, ~/cloud and ~/poses", True,
          lo=0.0, lo_open=True, hi=MAX_PUBLISH_RATE),
    Param("frame_id", str, "world", "frame of every published header", True, required=True),
    Param("markers", bool, True, "publish ~/markers", True),
    Param("cloud", bool, True, "publish ~/cloud", True),
    Param("bonds", bool, False, "add a LINE_LIST of bonds to ~/markers", True),
    Param("command_timeout", float, 0.5, "simulation seconds a force command holds; 0 = until replaced", True,
          lo=0.0),
    Param("max_force", float, 100.0, "force/torque magnitudes are clamped to this; 0 = no clamp", True, lo=0.0),
    Param("paused", bool, False, "simulation paused (also the ~/pause service)", True),
    Param("strict", bool, False, "an atom passing through a plane or another atom, or colliding atoms starting "
          "closer than 1, stops the simulation as a blow-up does (~/reset recovers)", True),
    Param("record", str, "", "bag directory to record into (rosbag2, MCAP); empty = no recording", False),
    Param("record_rate", float, 30.0, "Hz of simulation time at which states are recorded", False,
          lo=0.0, lo_open=True, hi=MAX_RATE),
    Param("threads", int, 0, "numba threads a batch of steps may use; 0 = numba's default (every core)", False,
          lo=0, hi=1024),
    Param("foxglove_port", int, 8765, "port of the Foxglove WebSocket server (docs/foxglove.md); 0 = no server",
          False, lo=0, hi=65535),
    Param("foxglove_host", str, "127.0.0.1", "address the Foxglove server binds; another one lets anyone who "
          "reaches it push the atoms", False, required=True),
)
BY_NAME = {p.name: p for p in PARAMETERS}
NAMES = tuple(BY_NAME)
DEFAULTS = {p.name: p.default for p in PARAMETERS}


def check(name: str, value) -> str | None:
    """The one validation of a parameter value: None if `value` is acceptable for parameter
    `name`, else one line naming the parameter and what is wrong."""
    p = BY_NAME.get(name)
    return f"unknown parameter {name}" if p is None else p.check(value)


def validate(name: str, value):
    """A parameter value -> its checked, normalised value (a float parameter as float); ParamError otherwise."""
    error = check(name, value)
    if error is not None:
        raise ParamError(error)
    return float(value) if BY_NAME[name].type is float else value


def find_sim_yaml() -> Path | None:
    """config/sim.yaml in the source tree, else share/atom_previz/config/sim.yaml of an install."""
    from atom_previz.engine.resources import packaged_file

    return packaged_file("sim.yaml")


def load_defaults() -> dict:
    """Parameter defaults: the table's, updated from config/sim.yaml when found."""
    values = dict(DEFAULTS)
    path = find_sim_yaml()
    if path is None:
        return values
    try:
        data = yaml.safe_load(path.read_text()) or {}
        params = next(iter(data.values()))["ros__parameters"]
    except Exception as e:  # noqa: BLE001 - a broken defaults file is a one-line startup error
        raise ParamError(f"{path}: cannot read parameter defaults: {' '.join(str(e).split())}") from None
    for k, v in params.items():
        if k in values:
            values[k] = v
    return values


def _cell(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return f"`{value}`" if value else '`""`'
    return repr(value)


def markdown_table() -> str:
    """The parameters table of docs/node.md (a test keeps the two equal)."""
    rows = ["| name | default | run time | values | meaning | flag |", "|---|---|---|---|---|---|"]
    for p in PARAMETERS:
        flags = " ".join(f"`{f}`" for f in ((p.flag,) + p.flags if p.name != "scene" else ("SCENE",)))
        rows.append(f"| `{p.name}` | {_cell(p.default)} | {'yes' if p.run_time else 'no'} | {p.range_text} | "
                    f"{p.description} | {flags} |")
    return "\n".join(rows) + "\n"
