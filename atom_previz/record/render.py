"""Pictures of a run, from a bag or straight from a scene (matplotlib, no display needed).

- filmstrip(): atoms as circles (radius 1, the paper's atom) in a projection, one frame per
  chosen step, the step and time under each (Figures 5-7 and 18);
- coordinate_plot(): one coordinate of chosen atoms against the iteration (Figures 2-3, 8-9, 14-17);
- animation(): the same circles as a GIF.

Fixed components are greyed as in the markers, and each plane is drawn behind the atoms as the
rectangle of it under them (a line when the view looks along it).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

VIEWS = ("auto", "xy", "xz", "yz", "iso")
AXES = {"x": 0, "y": 1, "z": 2}


class RenderError(ValueError):
    """Bad input for a picture (one line for the user)."""


@dataclass
class Trajectory:
    """Positions of all atoms at recorded instants."""

    name: str
    steps: np.ndarray  # (T,) int
    times: np.ndarray  # (T,) float
    x: np.ndarray  # (T, N, 3)
    group: np.ndarray  # (N,) component index per atom
    components: list  # names
    fixed: list = field(default_factory=list)  # indices of the fixed components
    planes: list = field(default_factory=list)  # (name, point (3,), unit normal (3,)) of each plane

    @property
    def n_atoms(self) -> int:
        return self.x.shape[1]


def from_scene(model, steps: int | None = None, every: int | None = None, keep=()) -> Trajectory:
    """Run a scene headless, keeping every `every`-th state (default: about 2000 states) and the steps in keep."""
    from atom_previz.engine import World

    steps = model.steps if steps is None else steps
    every = every or max(1, steps // 2000)
    stops = sorted({int(k) for k in keep if 0 < k < steps})
    w = World(model)
    xs, ss, ts = [w.state.x.copy()], [0], [0.0]
    while w.state.step < steps:
        nxt = (w.state.step // every + 1) * every
        while stops and stops[0] <= w.state.step:
            stops.pop(0)
        w.step(min(nxt, stops[0] if stops else steps, steps) - w.state.step)
        xs.append(w.state.x.copy())
        ss.append(w.state.step)
        ts.append(w.state.time)
    return Trajectory(model.name, np.array(ss), np.array(ts), np.array(xs), np.asarray(model.group),
                      [c.name for c in model.components], model.fixed_components(), model.planes_list())


def from_bag(bag, max_states: int = 2000, keep=()) -> Trajectory:
    """The cloud topic of a bag (atom, component fields), times from log times, steps from dt.

    Keeps at most about `max_states` states (evenly strided, the last one always, and those at the
    steps in keep), so that a long bag of a large scene does not fill the memory."""
    from atom_previz.record.cloud import cloud_array

    cloud_topics = [t for t, ty in bag.topics.items() if ty == "sensor_msgs/msg/PointCloud2"]
    if not cloud_topics:
        raise RenderError(f"{bag.directory}: no sensor_msgs/msg/PointCloud2 topic to draw atoms from")
    topic = sorted(cloud_topics, key=lambda t: (not t.endswith("/cloud"), t))[0]
    total = bag.counts().get(topic, 0)
    stride = max(1, math.ceil(total / max_states))
    info = bag.info
    dt = float(info.get("dt", "nan")) if info.get("dt") else float("nan")
    keep_ns = {round(int(s) * dt * 1e9) for s in keep} if keep and math.isfinite(dt) and dt > 0 else set()
    xs, ts = [], []
    group = None
    for k, (_, _, log_ns, data) in enumerate(bag.raw_messages(topics=[topic])):
        if k % stride and k != total - 1 and not (keep_ns and _near(log_ns, keep_ns, dt)):
            continue
        try:
            a = cloud_array(data)
        except ValueError as e:
            raise RenderError(f"{bag.directory}: {topic}: {e}") from None
        order = np.argsort(a["atom"], kind="stable")
        a = a[order]
        xs.append(np.stack([a["x"], a["y"], a["z"]], axis=1).astype(np.float64))
        ts.append(log_ns * 1e-9)
        if group is None:
            group = a["component"].astype(np.int64)
    if not xs:
        raise RenderError(f"{bag.directory}: {topic} has no messages")
    if len({x.shape[0] for x in xs}) != 1:
        raise RenderError(f"{bag.directory}: {topic}: the number of atoms changes during the bag")
    times = np.array(ts)
    steps = np.rint(times / dt).astype(np.int64) if math.isfinite(dt) and dt > 0 else np.arange(len(ts))
    try:
        names = [c[0] for c in json.loads(info.get("components", "[]"))]
    except (ValueError, TypeError, IndexError):
        names = []
    if len(names) <= int(group.max(initial=0)):
        names = [f"component {i}" for i in range(int(group.max(initial=0)) + 1)]
    try:  # bags recorded before these keys have neither: nothing greyed, no planes
        fixed = [int(i) for i in json.loads(info.get("fixed_components", "[]"))]
        planes = [(str(p[0]), np.asarray(p[1], float), np.asarray(p[2], float))
                  for p in json.loads(info.get("planes", "[]"))]
    except (ValueError, TypeError, IndexError):
        fixed, planes = [], []
    return Trajectory(info.get("scene", bag.directory.name), steps, times, np.stack(xs), group, names,
                      fixed, planes)


def parse_atoms(spec: str | None, traj: Trajectory) -> np.ndarray:
    """'0,3,5-9', 'ends' (first and last atom of each component) or None (all, or ends if many)."""
    n = traj.n_atoms
    if spec is None:
        spec = "all" if n <= 40 else "ends"
    if spec == "all":
        return np.arange(n)
    if spec == "ends":
        out = []
        for g in np.unique(traj.group):
            idx = np.flatnonzero(traj.group == g)
            out += [idx[0], idx[-1]] if idx.size > 1 else [idx[0]]
        return np.array(sorted(set(out)))
    out = []
    try:
        for part in spec.split(","):
            if "-" in part:
                a, b = part.split("-")
                out += range(int(a), int(b) + 1)
            else:
                out.append(int(part))
    except ValueError:
        raise RenderError(f"--atoms must look like '0,3,5-9', 'ends' or 'all', got {spec!r}") from None
    bad = [i for i in out if not 0 <= i < n]
    if bad:
        raise RenderError(f"--atoms: atom {bad[0]} does not exist (atoms are 0..{n - 1})")
    return np.array(sorted(set(out)))


def resolve_view(view: str, x: np.ndarray) -> str:
    """`auto` -> the plane of the two largest spreads of positions x (..., 3); other views as they are."""
    if view != "auto":
        return view
    spread = np.ptp(x.reshape(-1, 3), axis=0)
    keep = sorted(np.argsort(spread)[1:])
    return "xyz"[keep[0]] + "xyz"[keep[1]]


def _projection(view: str, x: np.ndarray):
    """(2D coordinates (..., 2), depth (...), axis labels) of positions x (..., 3)."""
    view = resolve_view(view, x)
    if view == "iso":
        az, el = math.radians(-60.0), math.radians(20.0)
        # camera looking at the origin from azimuth az, elevation el (z up)
        right = np.array([-math.sin(az), math.cos(az), 0.0])
        up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
        toward = np.cross(right, up)
        return np.stack([x @ right, x @ up], axis=-1), x @ toward, ("", "")
    i, j = AXES[view[0]], AXES[view[1]]
    k = 3 - i - j
    return x[..., [i, j]], x[..., k], (view[0], view[1])


def atom_colors(traj: Trajectory) -> np.ndarray:
    """RGB per atom: the component's colour in RViz, unless its name is a colour ("red", "blue")."""
    from matplotlib.colors import BASE_COLORS, CSS4_COLORS, to_rgb

    from atom_previz.record.palette import component_colors, greyed

    comp = component_colors(len(traj.components))
    for i, name in enumerate(traj.components):
        if name.lower() in CSS4_COLORS or name.lower() in BASE_COLORS:
            comp[i] = to_rgb(name.lower())
    fixed = [i for i in traj.fixed if i < len(comp)]
    comp[fixed] = greyed(comp[fixed])
    return comp[traj.group]


PLANE_PAD = 4.0  # radii a plane's rectangle reaches beyond the atoms over it


def plane_polygons(traj: Trajectory, view: str, x: np.ndarray) -> list[np.ndarray]:
    """(4, 2) projected corners of each plane's rectangle: the part of the plane under the atoms x
    (..., 3) of the frames drawn, PLANE_PAD wider on each side (a segment when the view is edge-on)."""
    pts = x.reshape(-1, 3)
    out = []
    for _, p, n in traj.planes:
        a = np.eye(3)[int(np.argmin(np.abs(n)))]  # the axis least along n: u, v span the plane
        u = np.cross(n, a)
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        cu, cv = (pts - p) @ u, (pts - p) @ v
        lo_u, hi_u = cu.min() - PLANE_PAD, cu.max() + PLANE_PAD
        lo_v, hi_v = cv.min() - PLANE_PAD, cv.max() + PLANE_PAD
        corners = np.array([p + su * u + sv * v for su, sv in ((lo_u, lo_v), (hi_u, lo_v), (hi_u, hi_v),
                                                                (lo_u, hi_v))])
        out.append(_projection(view, corners)[0])
    return out


def _draw_planes(ax, polygons) -> None:
    from matplotlib.patches import Polygon

    from atom_previz.record.palette import PLANE_RGBA

    for xy in polygons:
        ax.add_patch(Polygon(xy, closed=True, facecolor=PLANE_RGBA[:3], alpha=PLANE_RGBA[3],
                             edgecolor="dimgrey", linewidth=1.5, zorder=0))


def _near(log_ns: int, keep_ns: set, dt: float) -> bool:
    """True when log_ns is the log time of one of the kept steps (to a tenth of a step)."""
    return any(abs(log_ns - k) < 0.1 * dt * 1e9 for k in keep_ns)


def held_steps(steps) -> str:
    """The steps a trajectory holds, briefly: '0, 4, 7, ..., 4000 (1201 states)'."""
    steps = [int(s) for s in steps]
    if len(steps) <= 8:
        return ", ".join(map(str, steps))
    gaps = set(np.diff(steps).tolist())
    every = f" every {gaps.pop()}" if len(gaps) == 1 else ""
    return f"{', '.join(map(str, steps[:3]))}, ..., {steps[-1]} ({len(steps)} states{every})"


def choose_frames(traj: Trajectory, frames: int | None = None, at: list[int] | None = None) -> list[int]:
    """Indices into the trajectory: the states at the requested steps, or `frames` evenly spaced.

    A requested step the trajectory does not hold is an error naming the steps it holds."""
    if at:
        where = {int(s): i for i, s in enumerate(traj.steps)}
        missing = [s for s in at if s not in where]
        if missing:
            raise RenderError(f"--at {','.join(map(str, missing))}: no such step in {traj.name}; "
                              f"it holds steps {held_steps(traj.steps)}")
        return [where[s] for s in at]
    frames = max(1, min(frames or 8, len(traj.steps)))
    return [int(round(i)) for i in np.linspace(0, len(traj.steps) - 1, frames)]


def _draw_atoms(ax, xy, depth, colors, edge=True):
    from matplotlib.collections import EllipseCollection

    order = np.argsort(depth)  # far ones first (painter's order)
    coll = EllipseCollection(np.full(len(order), 2.0), np.full(len(order), 2.0), np.zeros(len(order)),
                             units="xy", offsets=xy[order], offset_transform=ax.transData,
                             facecolors=colors[order], edgecolors="black" if edge else "none",
                             linewidths=0.3 if edge else 0.0, alpha=0.9)
    ax.add_collection(coll)
    return coll, order


def _limits(xy: np.ndarray, pad: float = 1.5):
    lo = xy.reshape(-1, 2).min(axis=0) - pad
    hi = xy.reshape(-1, 2).max(axis=0) + pad
    return lo, hi


def filmstrip(traj: Trajectory, out: str, frames: int | None = None, at=None, view: str = "auto",
              columns: int | None = None, title: str | None = None, dpi: int = 110):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    idx = choose_frames(traj, frames, at)
    view = resolve_view(view, traj.x[idx])
    xy_all, depth_all, labels = _projection(view, traj.x[idx])
    lo, hi = _limits(xy_all)
    planes = plane_polygons(traj, view, traj.x[idx])
    cols = columns or min(len(idx), 4 if len(idx) > 4 else len(idx))
    rows = math.ceil(len(idx) / cols)
    span = hi - lo
    cell = 2.6
    aspect = span[1] / span[0] if span[0] > 0 else 1.0
    fig, axes = plt.subplots(rows, cols, figsize=(cell * cols, (max(1.2, cell * aspect) + 0.45) * rows + 0.5),
                             squeeze=False)
    colors = atom_colors(traj)
    for a, ax in enumerate(axes.ravel()):
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        if a >= len(idx):
            ax.axis("off")
            continue
        _draw_planes(ax, planes)
        _draw_atoms(ax, xy_all[a], depth_all[a], colors)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        k = idx[a]
        ax.set_xlabel(f"step {traj.steps[k]}   t = {traj.times[k]:.2f}", fontsize=9)
    if labels[0]:
        axes[0, 0].set_ylabel(f"{labels[0]} \u2192, {labels[1]} \u2191", fontsize=8)
    fig.suptitle(title or f"{traj.name}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)


def coordinate_plot(traj: Trajectory, out: str, axis: str = "y", atoms: str | None = None, title: str | None = None,
                    dpi: int = 110):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sel = parse_atoms(atoms, traj)
    colors = atom_colors(traj)
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    k = AXES[axis]
    seen = set()
    for i in sel:
        g = int(traj.group[i])
        label = traj.components[g] if g not in seen and len(traj.components) > 1 else None
        seen.add(g)
        ax.plot(traj.steps, traj.x[:, i, k], color=colors[i], lw=1.0, label=label)
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"{axis} of atom centre")
    ax.grid(alpha=0.3)
    if len(seen) > 1:
        ax.legend(fontsize=8, loc="best")
    shown = "all atoms" if len(sel) == traj.n_atoms else f"atoms {', '.join(map(str, sel[:12]))}" + (
        "..." if len(sel) > 12 else "")
    ax.set_title(title or f"{traj.name}: {axis} against iteration ({shown})", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)


def animation(traj: Trajectory, out: str, frames: int | None = None, view: str = "auto", fps: int = 15,
              title: str | None = None, dpi: int = 80, width: int = 400):
    """A GIF of the trajectory, `width` pixels wide (the height follows the view's aspect)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    idx = choose_frames(traj, frames or min(len(traj.steps), 90))
    view = resolve_view(view, traj.x[idx])
    xy_all, depth_all, labels = _projection(view, traj.x[idx])
    lo, hi = _limits(xy_all)
    span = hi - lo
    aspect = span[1] / span[0] if span[0] > 0 else 1.0
    scale = width / 400.0  # 400 px: 5 in at 80 dpi
    fig, ax = plt.subplots(figsize=(5.0 * scale, (max(2.0, 5.0 * aspect) + 0.4) * scale))
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xticks([])
    ax.set_yticks([])
    colors = atom_colors(traj)
    _draw_planes(ax, plane_polygons(traj, view, traj.x[idx]))
    coll, _ = _draw_atoms(ax, xy_all[0], depth_all[0], colors)
    label = ax.set_xlabel("")
    ax.set_title(title or traj.name, fontsize=9)

    def update(a):
        order = np.argsort(depth_all[a])
        coll.set_offsets(xy_all[a][order])
        coll.set_facecolors(colors[order])
        k = idx[a]
        label.set_text(f"step {traj.steps[k]}   t = {traj.times[k]:.2f}")
        return coll, label

    anim = FuncAnimation(fig, update, frames=len(idx), blit=False)
    anim.save(out, writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
