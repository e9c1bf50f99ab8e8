"""Rendering: a PNG and a GIF of a short episode come out as real, non-blank images."""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from fl_swarm_bringup.render import EpisodeRecorder, render_layout
from fl_swarm_sim.arena import Arena, ArenaConfig
from fl_swarm_sim.layouts import load_layout


def test_episode_png_and_gif(tmp_path: Path) -> None:
    # Prepare
    with Arena(ArenaConfig(num_robots=4, layout="train_4x4", seed=2)) as arena:
        recorder = EpisodeRecorder.for_arena(arena)
        recorder.record(arena.reset())
        for k in range(12):
            obs = arena.step(np.tile([0.2, 0.6 if k % 2 else -0.4], (4, 1)))
            recorder.record(obs)
            if k == 6:
                recorder.record(arena.reset_robots([1]))

        # Execute
        png = recorder.save_png(tmp_path / "episode.png")
        gif = recorder.save_gif(tmp_path / "episode.gif", every=4)
    layout_png = render_layout(load_layout("eval_real_4x3"), tmp_path / "layout.png")

    # Assert
    image = imageio.imread(png)
    assert image.shape[0] > 300 and image.shape[1] > 600
    assert len(np.unique(image.reshape(-1, image.shape[-1]), axis=0)) > 20  # not blank
    frames = imageio.mimread(gif)
    assert len(frames) == 5  # steps 0, 4, 8, 12 and the last (13)
    assert not np.array_equal(frames[0], frames[-1])  # the robots moved
    assert imageio.imread(layout_png).shape[0] > 200
