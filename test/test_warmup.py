"""`warmup`: compiles what runs need; a bad scene is one line."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_warmup_a_scene_and_a_bad_one():
    r = subprocess.run([sys.executable, "-m", "atom_previz", "warmup", "paper_4_1_bond"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "kernels for paper_4_1_bond compiled" in r.stdout, r.stderr
    r = subprocess.run([sys.executable, "-m", "atom_previz", "warmup", "no_such_scene"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no such scene file" in r.stderr
