#!/usr/bin/env python3
"""Soak: `sim pusher --record` + `controller` over DDS at real time for --duration s.

Reports the sim's and the controller's RSS at start (after --warmup) and end, sampled every 10 s into
out/soak/rss.csv; /diagnostics received vs expected (the node publishes it once per wall second) and
the longest gap; the bags written (one per episode: the script calls ~/reset every --reset-every s)
and whether each reads back. Prints one JSON object at the end.

    make soak                                  # 600 s
    .venv/bin/python scripts/soak.py --duration 60
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))


def rss_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return -1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="wall seconds at real time (600)")
    ap.add_argument("--warmup", type=float, default=20.0, help="seconds after the first /diagnostics before 'start'")
    ap.add_argument("--reset-every", type=float, default=60.0, help="call ~/reset every N s (0: never)")
    ap.add_argument("--out", default=str(ROOT / "out" / "soak"))
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", 0)) or 197)
    args = ap.parse_args()

    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    from ros_helpers import Client, ros_env, start_sim, stop

    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    env = ros_env(args.domain, {"PYTHONPATH": str(ROOT)})
    sim = start_sim(["pusher", "--record", str(out / "bag")], args.domain, env=env)
    ctl = start_sim([], args.domain, cmd=[sys.executable, "-m", "atom_previz", "controller"], env=env)
    client = Client(args.domain, "soak")
    arrivals = []
    client.node.create_subscription(DiagnosticArray, "/diagnostics",
                                    lambda msg: arrivals.append((time.monotonic(), msg)), 50)
    result = {"duration_s": args.duration}
    samples = []
    try:
        client.spin_until(lambda: arrivals or sim.poll() is not None, 240, "the sim's first /diagnostics")
        client.spin_for(args.warmup)
        t_start = time.monotonic()
        n_start = len(arrivals)
        rss0 = (rss_kib(sim.pid), rss_kib(ctl.pid))
        samples.append((0.0, *rss0))
        next_sample, next_reset, resets = t_start + 10, t_start + (args.reset_every or 1e18), 0
        while time.monotonic() - t_start < args.duration:
            client.spin_for(0.5)
            now = time.monotonic()
            if sim.poll() is not None or ctl.poll() is not None:
                result["died"] = {"sim": sim.poll(), "controller": ctl.poll()}
                break
            if now >= next_sample:
                samples.append((round(now - t_start, 1), rss_kib(sim.pid), rss_kib(ctl.pid)))
                next_sample += 10
            if now >= next_reset:
                r = client.call(Trigger, "/atom_previz/reset", Trigger.Request(), timeout=10)
                resets += bool(r.success)
                next_reset += args.reset_every
        t_end = time.monotonic()
        rss1 = (rss_kib(sim.pid), rss_kib(ctl.pid))
        samples.append((round(t_end - t_start, 1), *rss1))
        window = [t for t, _ in arrivals[n_start:] if t <= t_end]
        gaps = [b - a for a, b in zip([t_start] + window, window + [t_end])]
        expected = int((t_end - t_start) // 1.0)
        levels = {}
        for _, m in arrivals[n_start:]:
            levels[m.status[0].level] = levels.get(m.status[0].level, 0) + 1
        rtf = [float({kv.key: kv.value for kv in m.status[0].values}["real_time_factor"])
               for _, m in arrivals[n_start:]]
        rtf = [r for r in rtf if r == r and r > 0]  # nan/0 right after a reset (no window yet)
        result.update({
            "sim_rss_kib": {"start": rss0[0], "end": rss1[0], "max": max(s[1] for s in samples)},
            "controller_rss_kib": {"start": rss0[1], "end": rss1[1], "max": max(s[2] for s in samples)},
            "diagnostics": {"received": len(window), "expected_at_1hz": expected,
                            "dropped": max(0, expected - len(window)),
                            "gaps_over_1.5_s": sum(g > 1.5 for g in gaps), "longest_gap_s": round(max(gaps), 2),
                            "levels": {str(int.from_bytes(k, 'little') if isinstance(k, bytes) else k): v
                                       for k, v in levels.items()}},
            "real_time_factor": {"min": min(rtf) if rtf else None,
                                 "mean": round(sum(rtf) / len(rtf), 4) if rtf else None},
            "resets": resets,
        })
    finally:
        client.close()
        code_c, _, err_c = stop(ctl)
        code_s, _, err_s = stop(sim)
        (out / "sim.stderr").write_text(err_s)
        (out / "controller.stderr").write_text(err_c)
        with open(out / "rss.csv", "w") as f:
            f.write("t_s,sim_rss_kib,controller_rss_kib\n")
            f.writelines(f"{t},{a},{b}\n" for t, a, b in samples)
    from atom_previz.record.reader import Bag

    bags = sorted(p for p in out.iterdir() if p.is_dir() and p.name.startswith("bag"))
    readable = 0
    for b in bags:
        try:
            Bag(b)
            readable += 1
        except Exception:  # noqa: BLE001 - counted, reported
            pass
    result.update({"exit_codes": {"sim": code_s, "controller": code_c}, "bags": len(bags), "bags_readable": readable,
                   "tracebacks": ("Traceback" in err_s) + ("Traceback" in err_c)})
    print(json.dumps(result, indent=1))
    (out / "result.json").write_text(json.dumps(result, indent=1))
    ok = (not result.get("died") and readable == len(bags) > 0 and result["diagnostics"]["gaps_over_1.5_s"] == 0
          and not result["tracebacks"])
    return 0 if ok else 1


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(1))
    sys.exit(main())
