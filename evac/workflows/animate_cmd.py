"""``./run.sh animate RUN_DIR`` and ``./run.sh fig9 RUN_A RUN_B``: pictures of runs.

Both read run directories written with ``simulate ... --trajectories S`` (drawing code:
postprocess/fig9.py and postprocess/animate.py; no YADE needed).
"""
from __future__ import annotations

import os
import sys

FIG9_OUT = os.path.join("results", "fig9_t6.png")
GIF_WARN_BYTES = 10 * 1024 * 1024


def cmd_fig9(args) -> int:
    from postprocess.fig9 import make_fig9
    try:
        out = make_fig9([args.run_a, args.run_b], t=args.t, out=args.out)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


def cmd_animate(args) -> int:
    from postprocess.animate import animate_run

    def progress(k, n):
        if sys.stderr.isatty():
            print(f"\r  frame {k:4d} / {n}", end="", file=sys.stderr, flush=True)

    if args.fps <= 0:
        print("error: --fps must be > 0", file=sys.stderr)
        return 2
    try:
        out = animate_run(args.run_dir, out=args.out, fps=args.fps, every=args.every,
                          dpi=args.dpi, progress=progress)
    except (FileNotFoundError, ValueError, RuntimeError) as exc:
        if sys.stderr.isatty():
            print(file=sys.stderr)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if sys.stderr.isatty():
        print(file=sys.stderr)
    size = os.path.getsize(out)
    print(f"wrote {out} ({size / 1e6:.1f} MB)")
    if size > GIF_WARN_BYTES:
        print("note: over 10 MB; a coarser --every (e.g. 0.2) or a lower --dpi makes it smaller",
              file=sys.stderr)
    return 0


def register(sub) -> None:
    p = sub.add_parser("fig9", help="the paper's Fig. 9: two runs (policy A, policy B) at one time")
    p.add_argument("run_a", metavar="RUN_DIR_A", help="run directory of policy A (with trajectories.csv)")
    p.add_argument("run_b", metavar="RUN_DIR_B", help="run directory of policy B (with trajectories.csv)")
    p.add_argument("--t", type=float, default=6.0, help="time of the snapshot, s (default 6, the paper's)")
    p.add_argument("--out", default=FIG9_OUT, help=f"PNG to write (default {FIG9_OUT})")
    p.set_defaults(func=cmd_fig9)

    p = sub.add_parser("animate", help="animation (GIF) of one run with trajectories")
    p.add_argument("run_dir", metavar="RUN_DIR", help="run directory (with trajectories.csv)")
    p.add_argument("--out", default=None, help="file to write, .gif (or .mp4 with ffmpeg); "
                                               "default RUN_DIR/animation.gif")
    p.add_argument("--fps", type=int, default=10, help="frames per second (default 10)")
    p.add_argument("--every", type=float, default=None, metavar="S",
                   help="one frame every S seconds (default: every trajectory sample)")
    p.add_argument("--dpi", type=int, default=72, help="resolution (default 72: 864 px wide)")
    p.set_defaults(func=cmd_animate)
