"""The README's table of current figures, written from docs/bench.json (what `make bench` measures), so the
table and the run behind it cannot drift apart:

    python -m atom_previz.bench.table docs/bench.json README.md      # make bench runs this after the bench
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

BEGIN = "<!-- the figures table: written by `make bench` from docs/bench.json (atom_previz/bench/table.py) -->"
END = "<!-- end of the figures table -->"


def _m(rate: float) -> str:
    return f"{rate / 1e6:.1f} M"


def _ns(rate: float) -> str:
    return f"{1e9 / rate:.1f} ns"


def table(bench: dict) -> str:
    """The markdown of the figures in one `atom_previz bench --json` result."""
    chain, peer = bench["chain"], bench.get("peer") or "the peer"
    when = bench["machine"].get("date", "an unrecorded date")
    lines = [f"From `make bench` on {when} ({bench['machine']['cpus']} cores, best of the repetitions, {peer} in "
             "the same run at skins 0.4, 0.6 and 1.0, the engine at 0.4 and `skin: auto`, the best of each):", "",
             f"| | atom_previz | {peer} |", "|---|---|---|",
             f"| Section 4.6 ({bench['paper_4_6']['atoms']} atoms, {bench['paper_4_6']['steps']} steps) | "
             f"{bench['paper_4_6']['ms']:.1f} ms | – |"]
    ours1, skin04 = chain["ours_1"]["atom_steps_per_s"], chain["ours_1_by_skin"]["0.4"]["atom_steps_per_s"]
    if "lammps_1" in chain:
        theirs = f"{_m(chain['lammps_1']['atom_steps_per_s'])} (atom_previz {chain['ratio_1']:.2f}x)"
    else:
        theirs = "–"
    lines.append(f"| {chain['atoms']:,}-atom bonded chain, 1 core | {_m(ours1)} atom-steps/s ({_m(skin04)} at skin "
                 f"0.4) | {theirs} |")
    if "ours_2" in chain:
        theirs = _m(chain["lammps_2"]["atom_steps_per_s"]) if "lammps_2" in chain else "–"
        lines.append(f"| the same chain, 2 threads / 2 procs | {_m(chain['ours_2']['atom_steps_per_s'])} | {theirs} |")
    big = [s for s in bench.get("sweep", []) if s["atoms"] >= 1_000_000]
    if big:
        b = big[-1]
        theirs = _ns(b["lammps_1"]["atom_steps_per_s"]) if "lammps_1" in b else "–"
        lines.append(f"| {b['atoms']:,}-atom block with contacts, 1 thread | {_ns(b['ours_1']['atom_steps_per_s'])}"
                     f"/atom-step | {theirs} |")
        if "ours_2" in b:
            lines.append(f"| the same block, 2 threads | {_ns(b['ours_2']['atom_steps_per_s'])}/atom-step | – |")
    if "block_memory" in bench:
        mem = bench["block_memory"]
        lines.append(f"| the same block, peak memory | {mem['bytes_per_atom_scene']:.0f} B/atom for the scene "
                     f"({mem['bytes_per_atom_total']:.0f} with the process) | – |")
    return "\n".join(lines) + "\n"


def rewrite(text: str, bench: dict) -> str:
    """text with what stands between BEGIN and END replaced by table(bench)."""
    head, found, rest = text.partition(BEGIN + "\n")
    if not found or END not in rest:
        raise ValueError(f"no `{BEGIN}` ... `{END}` in the text")
    return head + BEGIN + "\n" + table(bench) + END + rest.split(END, 1)[1]


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m atom_previz.bench.table BENCH.json README.md", file=sys.stderr)
        return 2
    bench = json.loads(Path(argv[0]).read_text())
    readme = Path(argv[1])
    readme.write_text(rewrite(readme.read_text(), bench))
    print(f"{readme}: the figures table from {argv[0]}\n\n{table(bench)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
