"""ros/stats.py: the node's counters and last refusal, one place every refusal goes through. No ROS."""
from atom_previz.ros.stats import WARN_PERIOD, Stats


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_every_refusal_is_counted_kept_as_the_last_and_warned_once_a_period_per_kind():
    clock, lines = Clock(), []
    s = Stats(lines.append, clock)
    assert s.rejection_values() == {}
    s.reject("/clicked_point: point is [nan, 0.0, 0.0]; every value must be finite", "/clicked_point")
    assert s.rejected == 1 and s.rejection_values() == {
        "last_rejection": "/clicked_point: point is [nan, 0.0, 0.0]; every value must be finite",
        "since_rejection": 0.0}
    clock.t += 0.5
    s.reject("/clicked_point: point is [inf, 0.0, 0.0]; every value must be finite", "/clicked_point")
    s.reject("/w: wrench.force.x is nan; every value must be finite", "/w wrench.force")
    s.reject("oversized message (5 MB)", "foxglove size", foxglove=True)
    assert (s.rejected, s.foxglove_rejected) == (3, 1)
    assert s.rejection_values()["last_rejection"] == "oversized message (5 MB)"  # a client's refusal too
    assert lines == ["rejected: /clicked_point: point is [nan, 0.0, 0.0]; every value must be finite",
                     "rejected: /w: wrench.force.x is nan; every value must be finite",
                     "rejected: oversized message (5 MB)"]  # the second poke held back: same kind, within the period
    clock.t += WARN_PERIOD
    s.reject("/clicked_point: point is [nan, 1.0, 0.0]; every value must be finite", "/clicked_point")
    assert lines[-1].endswith("(and 1 more like it)")


def test_accepted_commands_count_clamps_and_pokes():
    s = Stats(lambda line: None)
    s.accept()
    s.accept(clamped=True)
    s.accept(poke=True)
    assert (s.accepted, s.clamped, s.pokes, s.rejected) == (3, 1, 1, 0)
