"""A human-readable summary of a dataset (one or many scenes), and plots of its trajectories."""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field

import numpy as np

from .datasets import Dataset, as_dataset
from .recording import AgentClass, Recording
from .windows import ShortSceneWarning, WindowConfig, build_windows, split_windows

CLASS_COLOURS = {AgentClass.PEDESTRIAN: "#1f77b4", AgentClass.VEHICLE: "#d62728", AgentClass.CYCLIST: "#2ca02c"}
SPLIT_ROWS = (("train", "train"), ("validation", "val"), ("test", "test"))


def third_differences(recording: Recording, agent_class: AgentClass | str | int = AgentClass.PEDESTRIAN) -> np.ndarray:
    """``|p[t] - 3 p[t-1] + 3 p[t-2] - p[t-3]|`` (metres) of the agents of one class, at the
    recording's rate, wherever the agent is present at all four frames. Returns a flat array."""
    sel = recording.is_class(agent_class)
    pos, pres = recording.positions[:, sel], recording.present[:, sel]
    if pos.shape[0] < 4:
        return np.zeros(0)
    d3 = pos[3:] - 3 * pos[2:-1] + 3 * pos[1:-2] - pos[:-3]
    ok = pres[3:] & pres[2:-1] & pres[1:-2] & pres[:-3]
    return np.linalg.norm(d3[ok], axis=-1)


def tracking_smoothness(data: "Dataset | Recording") -> tuple[float, int]:
    """How smoothed a dataset's tracks are: the median ``|third difference|`` of pedestrian
    positions at the data rate, in metres, over every scene (see :func:`third_differences`).

    A constant-acceleration track has 0; tracking noise of standard deviation ``s`` per axis
    gives about ``sqrt(20) * s * 1.18 = 5.3 s``. Returns (median, number of differences)."""
    ds = as_dataset(data)
    d = np.concatenate([third_differences(rec) for rec in ds.scenes])
    return (float(np.median(d)) if d.size else float("nan")), int(d.size)


@dataclass
class SplitRow:
    scenes: int
    windows: int
    targets: int  # target slots: what a per-target metric averages over
    pedestrians: int  # distinct pedestrians that are a target in at least one window


@dataclass
class DatasetSummary:
    name: str
    source: str
    scenes: int
    scene_frames: tuple[int, int, int]  # min, median, max frames per scene
    frames: int
    dt: float
    duration: float
    agents: dict[str, int]
    extent: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max (m), over all scenes
    speed_percentiles: dict[str, tuple[float, float, float, float, float]]  # class -> p5 .. p95 (m/s)
    smoothness: tuple[float, int]
    split_mode: str
    split: str
    rows: dict[str, SplitRow]
    mean_targets_test: float
    max_targets_test: int
    notes: list[str] = field(default_factory=list)
    windows: dict[str, int] = field(default_factory=dict)
    per_scene: list[tuple[str, str, int, float, int, int, int, int]] = field(default_factory=list)

    def format_per_scene(self) -> str:
        """One row per scene: id, split, frames, seconds, pedestrians, vehicles, windows, targets."""
        width = max([5] + [len(r[0]) for r in self.per_scene]) + 2
        head = f"{'frames':>7}{'seconds':>9}{'peds':>6}{'cars':>6}{'windows':>9}{'targets':>9}"
        lines = [f"  {'scene':<{width}}{'split':<12}{head}"]
        for sid, split, frames, secs, peds, cars, wins, targets in self.per_scene:
            lines.append(f"  {sid:<{width}}{split:<12}{frames:>7}{secs:>9.1f}{peds:>6}{cars:>6}{wins:>9}{targets:>9}")
        return "\n".join(lines)

    def format(self) -> str:
        x0, x1, y0, y1 = self.extent
        hz = 1 / self.dt
        plural = "s" if self.scenes != 1 else ""
        lines = [f"dataset     {self.name} ({self.scenes} scene{plural}; source {self.source})"]
        if self.scenes == 1:
            lines.append(
                f"frames      {self.frames} at dt = {self.dt:g} s ({hz:g} Hz), duration {self.duration:.1f} s "
                f"({self.duration / 60:.1f} min)"
            )
        else:
            lo, med, hi = self.scene_frames
            lines.append(
                f"frames      {self.frames} at dt = {self.dt:g} s ({hz:g} Hz) in {self.scenes} scenes of "
                f"{lo}-{hi} frames (median {med}), duration {self.duration:.1f} s ({self.duration / 60:.1f} min)"
            )
        lines += [
            "agents      " + ", ".join(f"{k} {v}" for k, v in self.agents.items())
            + f" (total {sum(self.agents.values())})",
            f"extent      x [{x0:.1f}, {x1:.1f}] m, y [{y0:.1f}, {y1:.1f}] m ({x1 - x0:.1f} x {y1 - y0:.1f} m)"
            + (" over all scenes" if self.scenes > 1 else ""),
            "speed m/s   percentiles 5 / 25 / 50 / 75 / 95 (frames with a known velocity)",
        ]
        for cls, p in self.speed_percentiles.items():
            lines.append(f"  {cls:<11}" + " / ".join(f"{v:.2f}" for v in p))
        med, n = self.smoothness
        lines.append(
            f"smoothness  median |third difference| of pedestrian positions at {hz:g} Hz: "
            + (f"{med:.4f} m ({n} differences)" if n else "n/a (no pedestrian present 4 frames running)")
        )
        lines.append(f"split       {self.split}")
        lines.append(f"  {'split':<11}{'scenes':>7}{'windows':>9}{'targets':>9}{'pedestrians':>13}")
        for name, row in self.rows.items():
            lines.append(f"  {name:<11}{row.scenes:>7}{row.windows:>9}{row.targets:>9}{row.pedestrians:>13}")
        lines.append(
            f"windows     test: {self.mean_targets_test:.2f} targets per window on average, "
            f"at most {self.max_targets_test}"
        )
        for note in self.notes:
            lines.append(f"note        {note}")
        return "\n".join(lines)


def summarize(data: "Dataset | Recording", config: WindowConfig | None = None) -> DatasetSummary:
    """Counts, rate, extent, speed percentiles (over frames with a known velocity), the tracking
    smoothness and, per split, scenes, windows, target slots and distinct target pedestrians."""
    cfg = config or WindowConfig()
    ds = as_dataset(data)
    agents = {c.name.lower(): sum(int((rec.agent_class == c).sum()) for rec in ds.scenes) for c in AgentClass}
    pos = np.concatenate([rec.positions[rec.present] for rec in ds.scenes])
    percentiles = {}
    for cls in AgentClass:
        sel = [rec.agent_class == cls for rec in ds.scenes]
        s = np.concatenate([rec.speed()[:, m][rec.velocity_known[:, m]] for rec, m in zip(ds.scenes, sel, strict=True)])
        if s.size:
            percentiles[cls.name.lower()] = tuple(float(v) for v in np.percentile(s, [5, 25, 50, 75, 95]))
    ws = build_windows(ds, cfg)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ShortSceneWarning)
        sp = split_windows(ws, ds, cfg)
    notes = [str(w.message) for w in caught if issubclass(w.category, ShortSceneWarning)]
    rows = {}
    for label, attr in SPLIT_ROWS:
        idx = getattr(sp, attr)
        rows[label] = _row(ws, idx)
    rows["all"] = _row(ws, np.arange(len(ws)))
    test_targets = ws.n_targets[sp.test]
    frames = np.array([rec.num_frames for rec in ds.scenes])
    per_scene = []
    for i, rec in enumerate(ds.scenes):
        mine = ws.scene_index == i
        split_name = (ds.split_of(rec.scene_id) or "unused") if ds.split_mode == "scene" else "by time"
        per_scene.append((
            rec.scene_id, split_name, rec.num_frames, rec.duration, int(rec.is_class(AgentClass.PEDESTRIAN).sum()),
            int(rec.is_class(AgentClass.VEHICLE).sum()), int(mine.sum()), int(ws.n_targets[mine].sum()),
        ))
    if ds.split_mode == "time":
        split = (
            f"by time, {cfg.obs_len}+{cfg.pred_len} frames, stride {cfg.stride}; test = forecast frame in the first "
            f"{cfg.test_fraction:.0%} of each scene's frames; val = last {cfg.val_fraction:.0%} of the rest; "
            + sp.describe()
        )
    else:
        split = (
            f"by scene ({ds.name}'s scene split), {cfg.obs_len}+{cfg.pred_len} frames, stride {cfg.stride}; "
            + sp.describe()
        )
    return DatasetSummary(
        name=ds.name,
        source=ds.source or ds.scenes[0].source,
        scenes=len(ds),
        scene_frames=(int(frames.min()), int(np.median(frames)), int(frames.max())),
        frames=int(frames.sum()),
        dt=ds.dt,
        duration=float(sum(rec.duration for rec in ds.scenes)),
        agents=agents,
        extent=(float(pos[:, 0].min()), float(pos[:, 0].max()), float(pos[:, 1].min()), float(pos[:, 1].max())),
        speed_percentiles=percentiles,
        smoothness=tracking_smoothness(ds),
        split_mode=ds.split_mode,
        split=split,
        rows=rows,
        mean_targets_test=float(test_targets.mean()) if test_targets.size else 0.0,
        max_targets_test=int(test_targets.max()) if test_targets.size else 0,
        notes=notes,
        windows={"all": len(ws), "train": len(sp.train), "val": len(sp.val), "test": len(sp.test)},
        per_scene=per_scene,
    )


def _row(ws, idx: np.ndarray) -> SplitRow:
    if not len(idx):
        return SplitRow(0, 0, 0, 0)
    is_t = ws.is_target[idx]
    scene = np.broadcast_to(ws.scene_index[idx][:, None], is_t.shape)[is_t]
    agent = ws.agent_index[idx][is_t]
    pairs = np.unique(scene.astype(np.int64) * (int(agent.max()) + 1) + agent)
    return SplitRow(
        scenes=int(len(np.unique(ws.scene_index[idx]))),
        windows=int(len(idx)),
        targets=int(ws.n_targets[idx].sum()),
        pedestrians=int(len(pairs)),
    )


# ---------------------------------------------------------------------------- plots
def _draw_tracks(ax, recording: Recording, solid_until: int | None = None, *, lw: float = 0.9) -> None:
    from matplotlib.collections import LineCollection

    # segments between consecutive present frames, all agents at once
    both = recording.present[1:] & recording.present[:-1]
    t_idx, n_idx = np.nonzero(both)
    seg = np.stack([recording.positions[t_idx, n_idx], recording.positions[t_idx + 1, n_idx]], axis=1)
    solid = np.ones(len(t_idx), bool) if solid_until is None else (t_idx + 1 < solid_until)
    cls = recording.agent_class[n_idx]
    for c, colour in CLASS_COLOURS.items():
        for flag, alpha, width in ((False, 0.12, 0.6 * lw / 0.9), (True, 0.7, lw)):
            m = (cls == c) & (solid == flag)
            if m.any():
                ax.add_collection(LineCollection(seg[m], colors=colour, alpha=alpha, linewidths=width))
    pos = recording.positions[recording.present]
    pad = 2.0
    ax.set_xlim(pos[:, 0].min() - pad, pos[:, 0].max() + pad)
    ax.set_ylim(pos[:, 1].min() - pad, pos[:, 1].max() + pad)
    ax.set_aspect("equal")


def plot_dataset(
    data: "Dataset | Recording", path: str | os.PathLike, config: WindowConfig | None = None, *, max_scenes: int = 12
) -> None:
    """Draw every trajectory coloured by class. One scene: one panel, the test period solid and
    the rest faint. Several scenes: a grid of the first ``max_scenes`` (one panel each, titled with
    the scene's split). Written atomically (PNG, PDF or SVG by extension)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    cfg = config or WindowConfig()
    ds = as_dataset(data)
    handles = [Line2D([], [], color=col, lw=2, label=c.name.lower()) for c, col in CLASS_COLOURS.items()]
    if len(ds) == 1 and ds.split_mode == "time":
        recording = ds.scenes[0]
        ws = build_windows(ds, cfg)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ShortSceneWarning)
            sp = split_windows(ws, ds, cfg)
        test_end = sp.test_frames[1]
        fig, ax = plt.subplots(figsize=(9, 7), dpi=120)
        _draw_tracks(ax, recording, test_end)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        t_end = recording.times[max(min(test_end, recording.num_frames) - 1, 0)] - recording.times[0]
        ax.set_title(
            f"{ds.name}: {recording.num_agents} agents over {recording.duration / 60:.1f} min\n"
            f"solid: test period (first {t_end / 60:.1f} min, {len(sp.test)} windows); faint: train/val"
        )
        ax.legend(handles=handles, loc="upper right")
    else:
        scenes = ds.scenes[:max_scenes]
        cols = min(4, len(scenes))
        rows = math.ceil(len(scenes) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.2 * rows + 0.6), dpi=110, squeeze=False)
        for ax, rec in zip(axes.flat, scenes, strict=False):
            _draw_tracks(ax, rec, lw=0.8)
            split = ds.split_of(rec.scene_id) if ds.split_mode == "scene" else "time split"
            title = f"{rec.scene_id} ({split or 'unused'})\n{rec.num_agents} agents, {rec.duration:.0f} s"
            ax.set_title(title, fontsize=8)
            ax.tick_params(labelsize=7)
        for ax in list(axes.flat)[len(scenes):]:
            ax.axis("off")
        shown = f"first {len(scenes)} of {len(ds)} scenes" if len(ds) > len(scenes) else f"{len(ds)} scenes"
        fig.suptitle(f"{ds.name}: {shown} (x right, y up, metres)", fontsize=10)
        fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 1) if len(ds) > 1 or ds.split_mode != "time" else None)
    _atomic_savefig(fig, path)
    plt.close(fig)


def plot_recording(recording: Recording, path: str | os.PathLike, config: WindowConfig | None = None) -> None:
    """One recording's trajectories (see :func:`plot_dataset`)."""
    plot_dataset(recording, path, config)


def _atomic_savefig(fig, path: str | os.PathLike) -> None:
    from .atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp)
