"""`verify BAG`: replay a bag's recorded commands headless and check every recorded state is reproduced."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("bag", metavar="BAG", help="a bag directory recorded by `sim --record` or `run --record`")


def main(args) -> int:
    from atom_previz.console import fail
    from atom_previz.engine import SceneError
    from atom_previz.record.reader import BagError
    from atom_previz.record.replay import replay_bag

    try:
        r = replay_bag(args.bag)
    except (BagError, SceneError) as e:
        return fail(str(e))
    except OSError as e:
        return fail(f"cannot read '{args.bag}': {e.strerror or e}")
    except KeyError as e:
        return fail(f"{args.bag}: not an atom_previz bag (no {e} in its atom_previz metadata)")
    print(f"{args.bag}: {r.commands} commands ({r.rejected} rejected again), {r.states_equal}/{r.states_compared} "
          f"recorded states reproduced exactly (x y z vx vy vz of every atom, as float32), "
          f"max |diff| {r.max_abs_diff:.3g}, up to step {r.last_step}")
    if r.recorded_fault:
        print(f"recorded fault: {r.recorded_fault}\nreplayed fault: {r.fault or 'none'}")
    if r.energy:
        terms = ", ".join(f"{k} {v:.6g}" for k, v in r.energy.items())
        print(f"energy at step {r.last_step} (replayed): {sum(r.energy.values()):.6g} ({terms})")
    if r.first_mismatch:
        print(f"first difference: {r.first_mismatch}")
    for n in r.notes:
        print(f"note: {n}")
    if r.torque_commands and not r.exact:
        print(f"note: {r.torque_commands} wrench(es) with torque: re-spread at the node's wall-clock chunk "
              "boundaries, so only approximately reproducible")
        return 0
    if not r.exact or bool(r.recorded_fault) != bool(r.fault):
        return 1
    return 0
