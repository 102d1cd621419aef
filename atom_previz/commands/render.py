"""`render BAG_OR_SCENE -o out.png`: a filmstrip, a coordinate-vs-iteration plot (--plot) or a GIF (--gif)."""
from __future__ import annotations

from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("source", metavar="BAG_OR_SCENE",
                   help="a bag directory / .mcap file, or a scene file or packaged scene name (run headless)")
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="the picture to write (.png, .svg, .pdf, .gif)")
    p.add_argument("--plot", choices=("x", "y", "z"), help="plot this coordinate of atoms against the iteration")
    p.add_argument("--gif", action="store_true", help="write an animation (GIF) instead of a filmstrip")
    p.add_argument("--view", choices=("auto", "xy", "xz", "yz", "iso"), default="auto",
                   help="projection of the circles (default auto: the plane of largest spread; iso: oblique 3D)")
    p.add_argument("--frames", type=int, help="number of frames, evenly spaced (filmstrip default 8, GIF 90)")
    p.add_argument("--at", metavar="STEPS", help="filmstrip frames at these steps, e.g. 0,200,400,870")
    p.add_argument("--columns", type=int, help="filmstrip frames per row (default 4)")
    p.add_argument("--atoms", metavar="LIST", help="--plot: atoms to draw, e.g. 0-4,9 or 'ends' (default all, "
                                                   "or the first and last of each component if more than 40)")
    p.add_argument("--steps", type=int, help="scene only: steps to run (default: the scene's)")
    p.add_argument("--title", help="picture title (default: the scene name)")
    p.add_argument("--width", type=int, default=400, metavar="PX",
                   help="--gif: the animation's width in pixels (default 400; the height follows the view)")


def main(args) -> int:
    from atom_previz.console import fail
    from atom_previz.record import render as r

    out = Path(args.output)
    if not out.parent.is_dir():
        return fail(f"-o {args.output}: directory '{out.parent}' does not exist")
    if args.frames is not None and args.frames < 1:
        return fail(f"--frames must be >= 1, got {args.frames}")
    if args.columns is not None and args.columns < 1:
        return fail(f"--columns must be >= 1, got {args.columns}")
    if args.steps is not None and args.steps < 1:
        return fail(f"--steps must be >= 1, got {args.steps}")
    if not 16 <= args.width <= 4096:
        return fail(f"--width must be from 16 to 4096 pixels, got {args.width}")
    at = None
    if args.at:
        try:
            at = [int(s) for s in args.at.split(",") if s.strip()]
        except ValueError:
            return fail(f"--at must be a comma-separated list of steps, got {args.at!r}")
    gif = args.gif or out.suffix.lower() == ".gif"
    if gif and out.suffix.lower() != ".gif":
        return fail(f"--gif writes a .gif file; got -o {args.output}")
    if not gif and out.suffix.lower() not in (".png", ".svg", ".pdf", ".jpg", ".jpeg"):
        return fail(f"-o {args.output}: use .png, .svg, .pdf or .jpg (or .gif with --gif)")
    try:
        traj = _trajectory(args, at or ())
        if args.plot:
            r.coordinate_plot(traj, str(out), args.plot, args.atoms, args.title)
        elif gif:
            r.animation(traj, str(out), args.frames, args.view, title=args.title, width=args.width)
        else:
            r.filmstrip(traj, str(out), args.frames, at, args.view, args.columns, args.title)
    except r.RenderError as e:
        return fail(str(e))
    except OSError as e:
        return fail(f"cannot write {args.output}: {e.strerror or e}")
    print(f"wrote {out}")
    return 0


def _trajectory(args, keep=()):
    from atom_previz.engine import SceneError, SimulationError, load_scene
    from atom_previz.record import render as r
    from atom_previz.record.reader import Bag, BagError

    src = Path(args.source)
    if src.is_dir() or src.suffix == ".mcap":
        try:
            return r.from_bag(Bag(src), keep=keep)
        except BagError as e:
            raise r.RenderError(str(e)) from None
    try:
        model = load_scene(args.source)
    except SceneError as e:
        raise r.RenderError(f"{e} (and it is not a bag directory)") from None
    try:
        return r.from_scene(model, args.steps, keep=keep)
    except SimulationError as e:
        raise r.RenderError(f"{model.source}: {e}") from None
