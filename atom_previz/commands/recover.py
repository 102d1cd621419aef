"""`recover BAG`: make a killed recording readable again (every complete chunk, new summary, metadata.yaml)."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("bag", metavar="BAG", help="the bag directory of the killed recording")


def main(args) -> int:
    from atom_previz.console import fail
    from atom_previz.record.reader import BagError, recover

    try:
        r = recover(args.bag)
    except BagError as e:
        return fail(str(e))
    except OSError as e:
        return fail(f"cannot recover '{args.bag}': {e.strerror or e}")
    if r["was_complete"]:
        print(f"{args.bag}: the file was complete; rewrote it and metadata.yaml ({r['messages']} messages)")
    else:
        print(f"recovered {args.bag}: {r['messages']} messages in {r['chunks']} chunks, up to "
              f"t={r['kept_until_ns'] * 1e-9:.6g} s; dropped {r['dropped_bytes']} bytes of an unfinished chunk")
    return 0
