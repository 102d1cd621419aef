"""The command line: python -m atom_previz COMMAND ...

Each command is a module with add_arguments(parser) and main(args) -> int,
imported only when used (so `run` never imports rclpy).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from atom_previz.console import OneLineParser

# command -> (module, one-line help)
COMMANDS = {
    "run": ("atom_previz.commands.run", "run a scene headless and print a summary or the final state"),
    "scenes": ("atom_previz.commands.scenes", "list the packaged scenes"),
    "controller": ("atom_previz.commands.controller", "the ROS 2 controller node: an MLP or a script (--script)"),
    "demo": ("atom_previz.commands.demo", "sim + controller on one ROS graph: the pusher task end to end"),
    "render": ("atom_previz.commands.render", "draw a bag or a scene: filmstrip, coordinate plot (--plot) or GIF"),
    "play": ("atom_previz.commands.play", "republish a bag's topics with /clock at recorded speed (needs rclpy)"),
    "recover": ("atom_previz.commands.recover", "make a killed recording readable again (keeps complete chunks)"),
    "verify": ("atom_previz.commands.verify", "replay a bag's commands headless; check the recorded states repeat"),
    "train": ("atom_previz.commands.train", "train the packaged pusher controller (MLP, CMA-ES), headless"),
    "sim": ("atom_previz.commands.sim", "the ROS 2 node: run a scene live, take force commands, publish atoms"),
    "study": ("atom_previz.commands.study", "speed against accuracy: sweep integrators x dt, write charts and tables"),
    "advise": ("atom_previz.commands.advise", "the cheapest integrator and dt for a scene under an error tolerance"),
    "bench": ("atom_previz.commands.bench", "benchmark the engine (and LAMMPS if installed) on the same scenes"),
    "warmup": ("atom_previz.commands.warmup", "compile and cache the kernels a run or sim needs (make venv runs it)"),
}


def make_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="atom_previz", description="Previsualization in robotics with atoms.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs (docs/architecture.md, "numba's cache")
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in COMMANDS and not any(a in ("-h", "--help") for a in argv[1:]):
        # build only the parser of the command used (other commands may need rclpy)
        name = argv[0]
        module = importlib.import_module(COMMANDS[name][0])
        p = OneLineParser(prog=f"atom_previz {name}", description=COMMANDS[name][1])
        module.add_arguments(p)
        args = p.parse_args(argv[1:])
        return int(module.main(args) or 0)
    parser = make_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    return int(importlib.import_module(args._module).main(args) or 0)

