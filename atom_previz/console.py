"""What every executable here shares with its user: a user error is one line on stderr and exit
code 2 (`fail`), and a bad flag is reported the same way (`OneLineParser`), never a usage dump."""
from __future__ import annotations

import argparse
import sys


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad flag as one line, never a usage dump."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def fail(message: str, code: int = 2) -> int:
    """Print a user error as one line on stderr; return the exit code."""
    print(f"atom_previz: error: {message}", file=sys.stderr)
    return code
