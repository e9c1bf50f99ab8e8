"""The simulated overhead camera: frames the localiser reads back to the true poses."""

from __future__ import annotations

import numpy as np
import pytest

from fl_swarm_sim.camera import (
    ROBOT_MARKER_HEIGHT_M,
    CameraSimConfig,
    OverheadCamera,
    fit_camera_height,
    frame_steps,
)
from fl_swarm_sim.layouts import load_layout
from fl_swarm_sim.node_config import ConfigError, SimNodeConfig
from whycode_localiser.localiser import ArenaConfig, Localiser
from whycode_localiser.marker_format import CUT_RADIUS
from whycode_localiser.render import default_camera

POSES = np.array([[0.5, 0.6, 0.3], [3.2, 2.4, -2.0], [2.0, 1.5, 3.1]])


@pytest.fixture(scope="module")
def camera() -> OverheadCamera:
    return OverheadCamera(load_layout("eval_real_4x3"))


def test_incremental_frame_equals_the_whole_frame_rendered():
    # Prepare
    quiet = OverheadCamera(load_layout("eval_real_4x3"), CameraSimConfig(noise_sigma=0, flicker=0))
    # Execute
    fast, whole = quiet.render(POSES), quiet.render_full(POSES)
    # Assert: rounding of float32 vs float64 only
    assert fast.shape == (1080, 1920) and fast.dtype == np.uint8
    assert np.abs(fast.astype(int) - whole).max() <= 1


def test_localiser_reads_the_true_poses_back(camera):
    # Prepare
    localiser = Localiser(
        arena=ArenaConfig(robots={5: 0, 6: 1, 7: 2}, default_height=ROBOT_MARKER_HEIGHT_M)
    )
    # Execute: calibration (5 frames) and ID voting (3) first
    for k in range(8):
        result = localiser.process(camera.render(POSES), camera.model, 0.2 * k)
    # Assert
    assert result.calibrated
    for robot, (x, y, _, yaw) in result.robot_poses.items():
        tx, ty, tyaw = POSES[robot]
        assert np.hypot(x - tx, y - ty) < 1e-3
        assert abs((yaw - tyaw + np.pi) % (2 * np.pi) - np.pi) < np.radians(0.2)
    assert sorted(result.robot_poses) == [0, 1, 2]


def test_fitted_height_is_the_lowest_that_keeps_the_corners_in_frame(camera):
    # Prepare
    model = default_camera()
    # Execute
    height = fit_camera_height(model, (4.0, 3.0), 0.08, 40.0)
    # Assert: the 3 m side limits it (half vertical field of view 25.3°)
    assert 3.2 < height < 3.8
    assert fit_camera_height(model, (4.0, 3.0), 0.08, 80.0) > height
    paper = 0.5 * camera.config.marker_diameter * CUT_RADIUS
    assert camera.camera_height == pytest.approx(fit_camera_height(model, (4.0, 3.0), paper, 40.0))


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"camera": True}, "one shared arena"),
        ({"camera": True, "layout": "eval_real_4x3", "camera_rate_hz": 3.0}, "must divide"),
        ({"publish_ground_truth_pose": False}, "no pose would be published"),
        (
            {"camera": True, "layout": "eval_real_4x3", "publish_ground_truth_pose": False},
            "lockstep without ground-truth poses",
        ),
        ({"camera": True, "layout": "eval_real_4x3", "num_robots": 7}, "tell only 6"),
    ],
)
def test_bad_camera_parameters_are_refused_by_name(values, message):
    # Execute / Assert
    with pytest.raises(ConfigError, match=message):
        SimNodeConfig.from_values(values)


def test_camera_frame_on_every_kth_step():
    # Execute / Assert
    assert frame_steps(10.0, 5.0) == 2
    assert frame_steps(10.0, 10.0) == 1
    with pytest.raises(ValueError):
        frame_steps(10.0, 20.0)
