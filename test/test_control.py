"""Controllers in the loop, in process: the trained pusher MLP succeeds, zero and random ones do not."""
from pathlib import Path

import numpy as np
import pytest

from atom_previz.control import MLP, Env, PushTask
from atom_previz.control.tasks import ACT_SIZE, MAX_FORCE, OBS_SIZE
from atom_previz.engine import load_scene

ROOT = Path(__file__).resolve().parent.parent
WEIGHTS = ROOT / "config" / "controllers" / "pusher_mlp.json"


@pytest.fixture(scope="module")
def task():
    return PushTask()


def test_trained_controller_pushes_the_puck_to_the_target(task):
    net, meta = MLP.load(WEIGHTS)
    assert meta["task"] == "push" and "command" in meta and "seed" in meta
    assert task.episode(net)["success"]
    results = [task.episode(net, seed=s) for s in range(20)]  # the README's 20 of 20 (seeds 0-19)
    assert all(r["success"] for r in results), [round(r["score"], 2) for r in results]


def test_zero_and_random_controllers_fail(task):
    assert not task.episode(lambda f: np.zeros(2))["success"]
    rng = np.random.default_rng(0)
    wins = 0
    for _ in range(5):
        net = MLP((OBS_SIZE, 16, ACT_SIZE), rng.normal(0, 0.5, (OBS_SIZE + 1) * 16 + 17 * ACT_SIZE), MAX_FORCE)
        wins += task.episode(net, seed=int(rng.integers(1000)))["success"]
    assert wins <= 1


def test_env_observes_centroids_and_spreads_actuator_forces():
    m = load_scene("pusher")
    env = Env(m, observe=["hand", "puck", "hand/body"], control_dt=0.05)
    obs = env.reset()
    hand = m.component("hand")
    np.testing.assert_allclose(obs.position("hand"), m.x0[hand.start:hand.stop].mean(axis=0))
    np.testing.assert_allclose(obs.position("hand/body"), obs.position("hand"))
    env.step([[8.0, 0.0, 0.0]])
    # a total force of 8 on 4 atoms: each gets an acceleration of 2
    np.testing.assert_allclose(env.world.control.force[hand.start:hand.stop], [[2.0, 0, 0]] * 4)
    assert env.world.control.force[hand.stop:].sum() == 0
    assert env.observe().time == pytest.approx(0.05)
    with pytest.raises(KeyError, match="not a component or actuator"):
        Env(m, observe=["gripper"])


def test_weights_file_errors_are_one_line(tmp_path):
    bad = tmp_path / "w.json"
    bad.write_text("{}")
    with pytest.raises(ValueError, match="not a controller weights file"):
        MLP.load(bad)
