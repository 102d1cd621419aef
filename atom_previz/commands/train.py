"""`train`: train the packaged pusher controller (an MLP) with CMA-ES, headless."""
from __future__ import annotations

DEFAULT_OUT = "config/controllers/pusher_mlp.json"


def add_arguments(p) -> None:
    p.add_argument("--generations", type=int, default=60)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds-per-eval", type=int, default=4, help="perturbed episodes per candidate")
    p.add_argument("-o", "--out", default=DEFAULT_OUT, help=f"weights file (default {DEFAULT_OUT})")


def main(args) -> int:
    import shlex
    import sys

    from atom_previz.console import fail
    from atom_previz.control.train import train

    if args.generations < 1 or args.seeds_per_eval < 1:
        return fail("--generations and --seeds-per-eval must be >= 1")
    net, stats = train(args.generations, args.seed, args.seeds_per_eval)
    command = "python -m atom_previz train " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    net.save(args.out, task="push", scene="pusher", command=command.strip(), seed=args.seed, **stats)
    print(f"wrote {args.out}: {stats}")
    return 0
