"""Animation of one run: the Fig. 9 drawing (:mod:`postprocess.fig9`) over time.

One frame per trajectory sample (``trajectories.csv``), or per ``every`` seconds
(rounded to a whole number of samples); the time, the number evacuated and each
exit's count are in every frame, and (from events.csv) the exits closed and the blocks
at the frame's time (docs/model.md §12). GIF through matplotlib's PillowWriter (frames are
mapped to one fixed palette as they are grabbed, so a 200-frame corridor run stays a
few MB and needs one byte a pixel a frame); MP4 through FFMpegWriter when ffmpeg is present.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from evac import columns as C
from evac.run import rundir

from . import fig9 as F

FRAME, INSIDE = "frame", "inside"


def compute_frames(traj_df: pd.DataFrame, every: float | None = None,
                   agents_df: pd.DataFrame | None = None) -> pd.DataFrame:
    """The frames of an animation: columns frame, t, inside, evacuated.

    Frame times are the trajectory sample times, every k-th with k = round(every /
    sample interval) (k >= 1; all samples when ``every`` is None or not above the
    interval). ``inside``: rows of that sample; ``evacuated``: agents with t_exit <= t
    (NaN without ``agents_df``).
    """
    times = F.sample_times(traj_df)
    if len(times) == 0:
        raise ValueError("no trajectory samples to animate")
    dt = F.sample_interval(times)
    step = 1
    if every is not None:
        if not every > 0:
            raise ValueError(f"every must be > 0 s, got {every}")
        if math.isfinite(dt) and every > dt:
            step = max(1, int(round(every / dt)))
    times = times[::step]
    t_all = traj_df[C.T].to_numpy(float)
    inside = [int(np.isclose(t_all, t, rtol=0, atol=1e-9).sum()) for t in times]
    if agents_df is not None:
        te = pd.to_numeric(agents_df[C.T_EXIT], errors="coerce").to_numpy(float)
        te = np.sort(te[np.isfinite(te)])
        ev = np.searchsorted(te, times + 1e-9, side="right").astype(float)
    else:
        ev = np.full(len(times), np.nan)
    return pd.DataFrame({FRAME: np.arange(len(times)), C.T: times, INSIDE: inside,
                         C.EVACUATED: ev})


def gif_palette(colours) -> list[tuple[int, int, int]]:
    """A fixed GIF palette (<= 256 RGB colours): the drawing's colours, and blends of
    each with the backgrounds it is drawn on (the anti-aliased edges). The same palette
    in every frame: no colour flicker, and frames compress as deltas."""
    from matplotlib.colors import to_rgb

    base = []
    for c in list(colours) + [F.NO_TARGET, F.WALL, F.FLOOR, F.AREA_EDGE, "#ffffff", "#000000",
                              "#202020", "#555555", "#808080", "#c0c0c0", "#e0e0e0"]:
        rgb = tuple(float(v) for v in to_rgb(c))
        if rgb not in base:
            base.append(rgb)
    grounds = [to_rgb(c) for c in ("#ffffff", F.FLOOR, F.WALL, "#202020")]
    pal = list(base)
    for c in base:
        for g in grounds:
            for a in (1 / 3, 2 / 3):
                pal.append(tuple(a * ci + (1 - a) * gi for ci, gi in zip(c, g)))
    out = []
    for c in pal:
        q = tuple(int(round(255 * v)) for v in c)
        if q not in out:
            out.append(q)
    return out[:256]


def _compact_pillow_writer(fps: int, colours):
    from matplotlib.animation import PillowWriter
    from PIL import Image

    nodither = getattr(getattr(Image, "Dither", Image), "NONE", 0)
    pal = gif_palette(colours)
    pal_img = Image.new("P", (1, 1))
    flat = [v for c in pal for v in c]
    pal_img.putpalette(flat + flat[-3:] * (256 - len(pal)))

    class CompactPillowWriter(PillowWriter):
        """PillowWriter keeping each frame as a paletted image (1 byte a pixel), all
        frames on one fixed palette (:func:`gif_palette`)."""

        def grab_frame(self, **savefig_kwargs):
            super().grab_frame(**savefig_kwargs)
            im = self._frames[-1].convert("RGB")
            self._frames[-1] = im.quantize(palette=pal_img, dither=nodither)

    return CompactPillowWriter(fps=fps)


def _writer(path: str, fps: int, colours=()):
    ext = Path(path).suffix.lower()
    if ext == ".gif":
        return _compact_pillow_writer(fps, colours)
    if ext == ".mp4":
        from matplotlib import animation
        if not animation.writers.is_available("ffmpeg"):
            raise RuntimeError(f"{path}: MP4 needs ffmpeg, which is not installed. "
                               "Fix: write a .gif instead (or install ffmpeg)")
        return animation.FFMpegWriter(fps=fps, bitrate=1800)
    raise ValueError(f"{path}: unknown animation format '{ext}'. Fix: end the name in .gif "
                     "(or .mp4 with ffmpeg)")


def plot_animation(scene, traj_df: pd.DataFrame, signs_df: pd.DataFrame,
                   frames: pd.DataFrame, path, radius: float, title: str = "",
                   agents_df: pd.DataFrame | None = None, n_evacuees: int | None = None,
                   threshold: float | None = None, fps: int = 10, dpi: int = 72,
                   width: float = 12.0, progress=None, events_df: pd.DataFrame | None = None) -> str:
    """Write the animation (one image per row of ``frames``) to ``path`` (.gif/.mp4);
    ``events_df`` (events.csv, docs/model.md §12): closed exits and blocks frame by frame."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = str(path)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    writer = _writer(path, fps, F.exit_colours(scene).values())
    w, h = F.figure_size(scene, 1, width)
    fig, ax = plt.subplots(figsize=(w, h))
    ex_texts = F.draw_scene(ax, scene)
    fig.tight_layout()
    n_tot = n_evacuees if n_evacuees is not None else int(traj_df[C.AGENT].nunique())
    # one sample per frame without scanning the whole table each time
    by_t = {round(float(t), 9): g for t, g in traj_df.groupby(C.T, sort=True)}
    dynamic: list = []
    with writer.saving(fig, path, dpi):
        for k, row in enumerate(frames.itertuples(index=False)):
            t = float(getattr(row, C.T))
            for a in dynamic:
                a.remove()
            snap = by_t.get(round(t, 9))
            snap = (F.compute_snapshot(traj_df, t) if snap is None else snap.reset_index(drop=True))
            snap = snap.assign(**{C.TARGET: snap[C.TARGET].fillna("").astype(str)})
            st = F.compute_sign_state(signs_df, t)
            ec = F.compute_exit_counts(agents_df, t, scene.exit_names) if agents_df is not None else None
            F.set_exit_counts(ex_texts, scene, ec)
            dynamic = [F.draw_evacuees(ax, scene, snap, radius)]
            if events_df is not None:
                dynamic += F.draw_closed_exits(ax, scene, F.compute_closed_exits(events_df, t))
                dynamic += F.draw_blocks(ax, F.compute_blocks(events_df, t))
            dynamic += F.draw_signs(ax, scene, st, F.compute_arm_counts(snap, scene), threshold)
            dynamic.append(F.target_legend(ax, scene, snap, bbox_to_anchor=(0.5, -0.11)))
            ev = getattr(row, C.EVACUATED)
            ev_s = (f"{int(ev):3d}" if ev == ev else f"{n_tot - len(snap):3d}")
            ax.set_title(f"{title}\nt = {t:5.1f} s    evacuated {ev_s} of {n_tot}    "
                         f"inside {len(snap):3d}", fontsize=11, loc="left")
            writer.grab_frame()
            if progress:
                progress(k + 1, len(frames))
    plt.close(fig)
    return path


def animate_run(run_dir, out=None, fps: int = 10, every: float | None = None,
                dpi: int = 72, progress=None) -> str:
    """Animation of one run directory; default ``RUN_DIR/animation.gif``."""
    r = F.load_run(run_dir)
    out = str(out) if out else os.path.join(str(run_dir), rundir.ANIMATION_GIF)
    frames = compute_frames(r.traj, every, r.agents)
    return plot_animation(r.scene, r.traj, r.signs, frames, out, r.radius,
                          title=f"{r.scene.name}: {r.title()}", agents_df=r.agents,
                          n_evacuees=r.n_evacuees, threshold=F.threshold_of(r.meta), fps=fps,
                          dpi=dpi, progress=progress, events_df=r.events)
