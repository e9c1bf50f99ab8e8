"""``fl-swarm evaluate RUN --animate``: a GIF of one evaluation episode per layout."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

from fl_swarm_sim import launcher

TINY = ["network.hidden_sizes=[16,16]", "ddpg.batch_size=8", "ddpg.learning_starts=8"]


@pytest.mark.slow
def test_evaluate_animate_writes_a_gif_of_one_episode_per_layout(tmp_path: Path) -> None:
    # Prepare: a trained two-robot run (one short episode each).
    argv = ["train", "--in-process", "--robots", "2", "--episodes", "1", "--steps", "40"]
    argv += ["--runs-dir", str(tmp_path), "--name", "run"]
    assert launcher.main(argv + [a for o in TINY for a in ("--set", o)]) == 0
    run_dir = tmp_path / "run"

    # Execute
    code = launcher.main(["evaluate", str(run_dir), "--episodes", "2", "--animate"])

    # Assert: one GIF per layout, named in evaluation.json, whose frames show robots moving.
    assert code == 0
    evaluation = json.loads((run_dir / "evaluation.json").read_text())
    for layout in ("train_4x4", "eval_real_4x3"):
        assert evaluation["layouts"][layout]["animation"] == f"eval_{layout}.gif"
        frames = imageio.mimread(run_dir / f"eval_{layout}.gif")
        assert 2 <= len(frames) <= 101
        assert not np.array_equal(frames[0], frames[-1])
