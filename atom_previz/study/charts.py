"""Charts of the study (matplotlib, Agg): one PNG per question."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

COLORS = {"euler": "tab:red", "symplectic_euler": "tab:blue", "velocity_verlet": "tab:green", "rk4": "tab:purple"}
STATUS_CODE = {"ok": 0, "slip": 1, "energy": 2, "blowup": 3}
STATUS_COLORS = ["#d9f0d3", "#fdae61", "#abd9e9", "#d7191c"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(n):
    cols = min(4, n)
    rows = math.ceil(n / cols)
    return rows, cols


def _series(results, name, integ, key):
    pts = sorted((r["dt"], r[key], r["evals_per_s"]) for r in results["rows"]
                 if r["scene"] == name and r["integrator"] == integ)
    return pts


def pareto(results, path):
    plt = _plt()
    cfg = results["config"]
    rows, cols = _grid(len(cfg.scenes))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax, name in zip(axes.flat, cfg.scenes):
        for integ in cfg.integrators:
            pts = [(c, e, d) for d, e, c in _series(results, name, integ, "pos_err") if np.isfinite(e) and e > 0]
            if not pts:
                continue
            c, e, d = zip(*pts)
            ax.loglog(c, e, "o-", ms=3, color=COLORS[integ], label=integ)
            # mark the paper's dt
            for ci, ei, di in pts:
                if abs(di - 0.01) < 1e-12:
                    ax.plot(ci, ei, "k*", ms=9, zorder=5)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("force evaluations / simulated s", fontsize=8)
        ax.set_ylabel("max position error", fontsize=8)
        ax.grid(True, which="major", alpha=0.3)
    for ax in list(axes.flat)[len(cfg.scenes):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("Error against cost, one line per integrator across dt (star: the paper's dt = 0.01); "
                 "lower left is better", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def convergence(results, path):
    plt = _plt()
    cfg = results["config"]
    rows, cols = _grid(len(cfg.scenes))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax, name in zip(axes.flat, cfg.scenes):
        for integ in cfg.integrators:
            pts = [(d, e) for d, e, _ in _series(results, name, integ, "pos_err") if np.isfinite(e) and e > 0]
            if not pts:
                continue
            d, e = zip(*pts)
            o = results["orders"][(name, integ)]
            lab = f"{integ}: {o['order']:.2f} ({o['theory']})" if math.isfinite(o["order"]) else f"{integ}: - ({o['theory']})"
            ax.loglog(d, e, "o-", ms=3, color=COLORS[integ], label=lab)
        ref = results["references"][name]
        ax.axhline(max(ref["err_est"], 1e-16), color="gray", ls=":", lw=1)
        ax.axvline(0.01, color="k", ls="--", lw=0.7)
        ax.set_title(name + ("" if _smooth(name) else "  (contact: kink of Eq. 4)"), fontsize=9)
        ax.set_xlabel("dt", fontsize=8)
        ax.set_ylabel("max position error", fontsize=8)
        ax.legend(fontsize=6, title="order measured (theory)", title_fontsize=6)
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(cfg.scenes):]:
        ax.axis("off")
    fig.suptitle("Error against dt with measured convergence order; dotted: reference error estimate, "
                 "dashed: dt = 0.01", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _smooth(name):
    from .scenes import STUDY_SCENES

    return STUDY_SCENES.get(name, {}).get("smooth", False)


def energy_drift(results, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for (integ, dt), r in sorted(results["long"].items()):
        de = np.abs(r["e"] - r["e0"]) / r["e0"]
        t = r["t"] / dt  # steps
        ls = "-" if abs(dt - 0.01) < 1e-12 else "--"
        ax.semilogy(t[1:], np.maximum(de[1:], 1e-17), ls, color=COLORS[integ],
                    label=f"{integ}, dt={dt:g}" + ("" if r["status"] == "ok" else f" ({r['status']} at step {r['steps']})"))
    ax.set_xlabel("steps")
    ax.set_ylabel("|E - E0| / E0")
    n = results["config"].long_steps
    ax.set_title(f"Energy error on the undamped bond (Fig. 2) over {n:,} steps", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def stability_map(results, path):
    plt = _plt()
    from .scenes import bond_omega

    cfg = results["config"]
    names = list(cfg.scenes)
    fig, ax = plt.subplots(figsize=(max(7, 0.75 * len(names) + 2), 4.5))
    width = 0.8 / len(cfg.integrators)
    for j, integ in enumerate(cfg.integrators):
        vals = []
        for name in names:
            s = results["stability"][(name, integ)]["stable_dt"]
            vals.append(s if s else np.nan)
        x = np.arange(len(names)) + (j - (len(cfg.integrators) - 1) / 2) * width
        ax.bar(x, vals, width, color=COLORS[integ], label=integ)
    ax.set_yscale("log")
    ax.axhline(0.01, color="k", ls="--", lw=0.8, label="paper's dt = 0.01")
    ax.axhline(2 / bond_omega(), color="gray", ls=":", lw=1, label="linear theory, one bond: dt = 2/omega")
    ax.set_xticks(np.arange(len(names)))
    ax.set_xticklabels(names, rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("largest stable dt")
    ax.set_title("Stability map: largest stable dt per integrator and scene\n"
                 "(unstable = blow-up, energy growth, or atoms going through a bond or each other)", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _status_grid(ax, table, speeds, dts, title):
    from matplotlib.colors import ListedColormap

    z = np.full((len(speeds), len(dts)), np.nan)
    for (dt, u), st in table.items():
        z[speeds.index(u), dts.index(dt)] = STATUS_CODE[st]
    ax.pcolormesh(np.arange(len(dts) + 1), np.arange(len(speeds) + 1), z, cmap=ListedColormap(STATUS_COLORS),
                  vmin=-0.5, vmax=3.5, edgecolors="white", linewidth=0.3)
    ax.set_xticks(np.arange(len(dts)) + 0.5)
    ax.set_xticklabels([f"{d:.2g}" for d in dts], rotation=60, fontsize=6)
    step = max(1, len(speeds) // 8)
    ax.set_yticks(np.arange(0, len(speeds), step) + 0.5)
    ax.set_yticklabels([f"{u:.3g}" for u in speeds[::step]], fontsize=6)
    ax.set_title(title, fontsize=8)
    if 0.01 in dts:
        ax.axvline(dts.index(0.01) + 0.5, color="k", ls="--", lw=0.7)


def _legend(fig):
    from matplotlib.patches import Patch

    fig.legend([Patch(color=c) for c in STATUS_COLORS], ["ok", "slip-through", "energy growth", "blow-up"],
               loc="lower center", ncol=4, fontsize=8)


def slip_map(results, path):
    plt = _plt()
    from .scenes import linear_slip_speed

    cfg = results["config"]
    speeds = sorted({k[3] for k in results["slip"]})
    dts = sorted({k[2] for k in results["slip"]})
    integs = [i for i in cfg.map_integrators]
    fig, axes = plt.subplots(2, len(integs), figsize=(3.2 * len(integs) + 1, 6.4), squeeze=False)
    uc = linear_slip_speed(cfg.slip_rest)
    for j, integ in enumerate(integs):
        for i, law in enumerate(("nonlinear", "linear")):
            table = {(d, u): r["status"] for (ig, lw, d, u), r in results["slip"].items() if ig == integ and lw == law}
            ax = axes[i, j]
            _status_grid(ax, table, speeds, dts, f"{law} bond, {integ}")
            if law == "linear":
                ax.axhline(np.interp(math.log(uc), np.log(speeds), np.arange(len(speeds))) + 0.5, color="k", lw=0.8)
            if j == 0:
                ax.set_ylabel("approach speed u", fontsize=8)
            if i == 1:
                ax.set_xlabel("dt", fontsize=8)
    fig.suptitle(f"Section 3.2 claim: two atoms bonded at rest length {cfg.slip_rest:g} approach head-on\n"
                 f"line: linear-law continuous-time threshold u = r sqrt(2/tau) = {uc:.3g}", fontsize=9)
    _legend(fig)
    fig.tight_layout(rect=(0, 0.05, 1, 0.93))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tunnel_map(results, path):
    plt = _plt()
    cfg = results["config"]
    speeds = sorted({k[2] for k in results["tunnel"]})
    dts = sorted({k[1] for k in results["tunnel"]})
    integs = list(cfg.map_integrators)
    fig, axes = plt.subplots(1, len(integs), figsize=(3.2 * len(integs) + 1, 3.8), squeeze=False)
    for j, integ in enumerate(integs):
        table = {(d, u): r["status"] for (ig, d, u), r in results["tunnel"].items() if ig == integ}
        ax = axes[0, j]
        _status_grid(ax, table, speeds, dts, integ)
        ax.set_xlabel("dt", fontsize=8)
        if j == 0:
            ax.set_ylabel("approach speed u", fontsize=8)
    fig.suptitle("Collision tunnelling: an atom at speed u\nhits an atom at rest head-on (Eq. 4)", fontsize=9)
    _legend(fig)
    fig.tight_layout(rect=(0, 0.08, 1, 0.9))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(results, out: Path) -> list[Path]:
    out = Path(out)
    paths = []
    for name, fn in (("pareto.png", pareto), ("convergence.png", convergence), ("energy_drift.png", energy_drift),
                     ("stability.png", stability_map)):
        fn(results, out / name)
        paths.append(out / name)
    if results["slip"]:
        slip_map(results, out / "slip_map.png")
        paths.append(out / "slip_map.png")
    if results["tunnel"]:
        tunnel_map(results, out / "tunnel_map.png")
        paths.append(out / "tunnel_map.png")
    return paths
