"""Train the PushTask MLP with CMA-ES against the headless engine (no ROS)."""
from __future__ import annotations

import time

import numpy as np

from .mlp import MLP
from .tasks import ACT_SIZE, MAX_FORCE, OBS_SIZE, PushTask

HIDDEN = 16


def evaluate(task: PushTask, net: MLP, seeds) -> tuple[float, list[dict]]:
    results = [task.episode(net, seed=s) for s in seeds]
    return float(np.mean([r["cost"] for r in results])), results


def train(generations: int = 60, seed: int = 0, seeds_per_eval: int = 4, sigma: float = 0.5, log=print):
    import cma

    task = PushTask()
    net = MLP((OBS_SIZE, HIDDEN, ACT_SIZE), scale=MAX_FORCE)
    es = cma.CMAEvolutionStrategy(np.zeros(net.n_params), sigma,
                                  {"seed": seed + 1, "verbose": -9, "maxiter": generations})
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    episodes = 0
    best = (np.inf, None)
    gen = 0
    while not es.stop():
        gen += 1
        seeds = [int(s) for s in rng.integers(0, 2**31 - 1, seeds_per_eval)]  # fresh perturbations each generation
        cand = es.ask()
        costs = []
        for p in cand:
            net.params = np.asarray(p)
            costs.append(evaluate(task, net, seeds)[0])
        episodes += len(cand) * len(seeds)
        es.tell(cand, costs)
        i = int(np.argmin(costs))
        if costs[i] < best[0]:
            best = (costs[i], np.array(cand[i]))
        log(f"generation {gen:3d}/{generations}: best cost {min(costs):7.3f}, median {np.median(costs):7.3f}, "
            f"{time.perf_counter() - t0:6.1f} s")
    # pick between the best sample and the distribution mean on held-out seeds
    held_out = list(range(1000, 1020))
    choices = []
    for p in (best[1], es.result.xfavorite):
        net.params = np.asarray(p)
        c, res = evaluate(task, net, held_out)
        choices.append((c, np.asarray(p), res))
    c, params, res = min(choices, key=lambda t: t[0])
    net.params = params
    stats = {"generations": gen, "episodes": episodes, "simulated_seconds": episodes * task.steps * task.env.control_dt,
             "wall_seconds": round(time.perf_counter() - t0, 1),
             "held_out_success_rate": float(np.mean([r["success"] for r in res])),
             "held_out_mean_final_distance": float(np.mean([r["score"] for r in res]))}
    return net, stats
