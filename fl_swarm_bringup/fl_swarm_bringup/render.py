"""Top-down pictures of what the robots did: a PNG of the arena(s) and an episode GIF.

Matplotlib's Agg backend draws off-screen (no display needed); imageio writes the GIF. Each
arena gets its own panel in its own frame (metres, origin at the inner lower-left corner):
walls and boxes in grey, starts as squares, goals as circles of the goal radius, trajectories
as lines, robots as footprint circles with a heading tick, and optionally the lidar hits.
Rendering costs tens of milliseconds a frame, so it is for humans, on request, never in the
training loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import imageio.v2 as imageio
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from fl_swarm_sim.arena import Arena, Observation
from fl_swarm_sim.layouts import Layout

FloatArray = npt.NDArray[np.float64]
_COLOURS = [plt.get_cmap("tab10")(k) for k in range(10)]


@dataclass
class EpisodeRecorder:
    """Collects poses, goals and scans step by step; draws them as a PNG or an animated GIF.

    Usage::

        recorder = EpisodeRecorder.for_arena(arena)
        recorder.record(arena.reset())
        for _ in range(n):
            recorder.record(arena.step(commands))
        recorder.save_png("episode.png")
        recorder.save_gif("episode.gif")
    """

    layout: Layout
    arena_index: npt.NDArray[np.int64]
    robot_radius: float
    goal_radius: float
    beam_angles: FloatArray
    lidar_offset: tuple[float, float]
    poses: list[FloatArray] = field(default_factory=list)
    goals: list[FloatArray] = field(default_factory=list)
    ranges: list[npt.NDArray[np.float32]] = field(default_factory=list)
    episode_ids: list[npt.NDArray[np.int64]] = field(default_factory=list)

    @classmethod
    def for_arena(cls, arena: Arena) -> EpisodeRecorder:
        cfg = arena.config
        return cls(
            layout=arena.layout,
            arena_index=np.asarray(arena.arena_index, dtype=np.int64),
            robot_radius=cfg.robot_radius,
            goal_radius=cfg.goal_radius,
            beam_angles=cfg.lidar.beam_angles(),
            lidar_offset=(cfg.lidar.offset[0], cfg.lidar.offset[1]),
        )

    def record(self, obs: Observation, *, hold: npt.NDArray[np.bool_] | None = None) -> None:
        """Append one observation (poses, goals, scans, episode ids). Robots in the (N,) mask
        ``hold`` repeat their previous frame instead (one whose shown episode is over)."""
        frame: tuple[npt.NDArray[Any], ...] = (
            obs.poses.copy(),
            obs.goals.copy(),
            obs.ranges.copy(),
            obs.episode_ids.copy(),
        )
        if hold is not None and self.poses:
            previous: tuple[npt.NDArray[Any], ...] = (
                self.poses[-1],
                self.goals[-1],
                self.ranges[-1],
                self.episode_ids[-1],
            )
            for now, before in zip(frame, previous, strict=True):
                now[hold] = before[hold]
        self.poses.append(frame[0])
        self.goals.append(frame[1])
        self.ranges.append(frame[2])
        self.episode_ids.append(frame[3])

    def save_png(self, path: str | Path, *, scans: bool = True, dpi: int = 110) -> Path:
        """Draw the whole recording (all trajectories, last poses) to a PNG."""
        if not self.poses:
            raise ValueError("nothing recorded")
        fig = self._draw(len(self.poses) - 1, scans=scans, dpi=dpi)
        out = Path(path)
        fig.savefig(out)
        plt.close(fig)
        return out

    def save_gif(
        self, path: str | Path, *, every: int = 2, fps: float = 10.0, dpi: int = 70
    ) -> Path:
        """Animate the recording, one frame per ``every`` steps, to a looping GIF."""
        if not self.poses:
            raise ValueError("nothing recorded")
        indices = list(range(0, len(self.poses), max(1, every)))
        if indices[-1] != len(self.poses) - 1:
            indices.append(len(self.poses) - 1)
        frames: list[Any] = [self.frame(k, dpi=dpi) for k in indices]  # imageio wants a list
        out = Path(path)
        imageio.mimsave(out, frames, duration=1000.0 / fps, loop=0)
        return out

    def frame(self, upto: int = -1, *, scans: bool = True, dpi: int = 70) -> npt.NDArray[np.uint8]:
        """(H, W, 3) RGB picture of the recording up to step ``upto`` (default: the last)."""
        if not self.poses:
            raise ValueError("nothing recorded")
        fig = self._draw(upto % len(self.poses), scans=scans, dpi=dpi)
        fig.canvas.draw()
        picture = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()  # type: ignore[attr-defined]
        plt.close(fig)
        return picture

    # ------------------------------------------------------------------ drawing
    def _draw(self, upto: int, *, scans: bool, dpi: int) -> Figure:
        # Only the arenas some robot of this world lives in (a one-robot world of a four-room
        # layout draws its own room); a layout without robots, all of them.
        shown = sorted({int(k) for k in self.arena_index}) or list(range(len(self.layout.arenas)))
        arenas = [self.layout.arenas[k] for k in shown]
        cols = min(len(arenas), 2)
        rows = math.ceil(len(arenas) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.0 * rows), dpi=dpi)
        flat = np.atleast_1d(axes).ravel()
        for ax in flat[len(arenas) :]:
            ax.set_axis_off()
        for panel, (k, spec) in enumerate(zip(shown, arenas, strict=True)):
            ax = flat[panel]
            for box in spec.solids:
                ax.add_patch(Polygon(box.corners(), closed=True, fc="0.55", ec="0.3", lw=0.5))
            robots = np.flatnonzero(self.arena_index == k)
            for i in robots:
                self._draw_robot(ax, int(i), upto, scans)
            t = spec.wall_thickness
            ax.set_xlim(-t - 0.05, spec.size[0] + t + 0.05)
            ax.set_ylim(-t - 0.05, spec.size[1] + t + 0.05)
            ax.set_aspect("equal")
            ax.set_title(
                f"{spec.name} (robots {', '.join(str(int(i)) for i in robots)})", fontsize=9
            )
            ax.tick_params(labelsize=7)
        fig.suptitle(f"{self.layout.name}: step {upto}", fontsize=10)
        fig.tight_layout()
        return fig

    def _draw_robot(self, ax: Axes, i: int, upto: int, scans: bool) -> None:
        colour = _COLOURS[i % len(_COLOURS)]
        episodes = np.array([e[i] for e in self.episode_ids[: upto + 1]])
        path = np.array([p[i] for p in self.poses[: upto + 1]])
        goals = np.array([g[i] for g in self.goals[: upto + 1]])
        current = episodes[-1]
        for episode in np.unique(episodes):
            sel = episodes == episode
            alpha = 1.0 if episode == current else 0.3
            ax.plot(path[sel, 0], path[sel, 1], "-", color=colour, lw=1.2, alpha=alpha)
            start = path[sel][0]
            ax.plot(start[0], start[1], "s", color=colour, ms=5, alpha=alpha)
            goal = goals[sel][0]
            ax.add_patch(
                Circle(tuple(goal), self.goal_radius, fc="none", ec=colour, ls="--", alpha=alpha)
            )
            ax.plot(goal[0], goal[1], "x", color=colour, ms=5, alpha=alpha)
        x, y, yaw = path[-1]
        if scans:
            ranges = self.ranges[upto][i].astype(np.float64)
            hit = np.isfinite(ranges)
            ox = x + math.cos(yaw) * self.lidar_offset[0] - math.sin(yaw) * self.lidar_offset[1]
            oy = y + math.sin(yaw) * self.lidar_offset[0] + math.cos(yaw) * self.lidar_offset[1]
            ang = yaw + self.beam_angles[hit]
            ax.scatter(
                ox + ranges[hit] * np.cos(ang), oy + ranges[hit] * np.sin(ang), s=1.5, color=colour
            )
        ax.add_patch(Circle((x, y), self.robot_radius, fc=colour, ec="k", lw=0.6, alpha=0.8))
        ax.plot(
            [x, x + self.robot_radius * math.cos(yaw)],
            [y, y + self.robot_radius * math.sin(yaw)],
            "k-",
            lw=1.0,
        )


def render_layout(layout: Layout, path: str | Path) -> Path:
    """A PNG of a layout alone (walls and boxes per arena), e.g. to check a new YAML file."""
    recorder = EpisodeRecorder(
        layout=layout,
        arena_index=np.zeros(0, dtype=np.int64),
        robot_radius=0.105,
        goal_radius=0.2,
        beam_angles=np.zeros(0),
        lidar_offset=(0.0, 0.0),
    )
    fig = recorder._draw(0, scans=False, dpi=110)
    fig.suptitle(layout.name, fontsize=10)
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out
