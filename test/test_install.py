"""Installed like a package (make venv installs it editable): usable from any folder, not only the repository."""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _outside(tmp_path, *args):
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}  # no PYTHONPATH: only what is installed
    return subprocess.run([sys.executable, *args], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture
def installed(tmp_path):
    r = _outside(tmp_path, "-c", "import atom_previz, sys; sys.stdout.write(atom_previz.__file__)")
    if r.returncode != 0 and "No module named 'atom_previz'" in r.stderr:
        pytest.skip(f"atom_previz is not installed in {sys.prefix} (make venv installs it)")
    assert r.returncode == 0, r.stderr
    return Path(r.stdout)


def test_import_and_cli_work_from_any_folder(tmp_path, installed):
    assert installed.name == "__init__.py" and installed.parent.name == "atom_previz"
    r = _outside(tmp_path, "-m", "atom_previz", "scenes")
    assert r.returncode == 0 and "paper_4_1_bond" in r.stdout, r.stderr
    r = _outside(tmp_path, "-m", "atom_previz", "run", "paper_4_1_bond", "--steps", "10", "--json")
    assert r.returncode == 0 and '"steps": 10' in r.stdout, r.stderr
    # a user's own controller script in their own folder
    (tmp_path / "mine.py").write_text("from atom_previz.engine import World, load_scene\n"
                                      "w = World(load_scene('paper_4_1_bond'))\nw.step(5)\nprint(w.state.step)\n")
    r = _outside(tmp_path, "mine.py")
    assert r.returncode == 0 and r.stdout.strip() == "5", r.stderr
