from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.ddpg import DDPGAgent, module_arrays
from fl_swarm_agent.fedavg import aggregate, soft_update

MakeConfig = Callable[..., AgentConfig]


def test_plain_mean_as_in_the_paper() -> None:
    # Prepare
    a = {"w": np.array([1.0, 2.0], np.float32), "b": np.array(0.0, np.float32)}
    b = {"w": np.array([3.0, 6.0], np.float32), "b": np.array(4.0, np.float32)}

    # Execute
    mean = aggregate([(a, 10), (b, 30)], weighted=False)

    # Assert
    assert mean["w"].tolist() == [2.0, 4.0] and float(mean["b"]) == 2.0
    assert mean["w"].dtype == np.float32


def test_weighted_by_samples() -> None:
    # (1×10 + 3×30) / 40 = 2.5 ; (2×10 + 6×30) / 40 = 5.0
    a = {"w": np.array([1.0, 2.0])}
    b = {"w": np.array([3.0, 6.0])}
    assert aggregate([(a, 10), (b, 30)])["w"].tolist() == [2.5, 5.0]


def test_mismatches_are_errors() -> None:
    with pytest.raises(ValueError, match="nothing"):
        aggregate([])
    with pytest.raises(ValueError, match="shape"):
        aggregate([({"w": np.zeros(2)}, 1), ({"w": np.zeros(3)}, 1)])
    with pytest.raises(ValueError, match="tensors"):
        aggregate([({"w": np.zeros(2)}, 1), ({"v": np.zeros(2)}, 1)])
    with pytest.raises(ValueError, match="positive sum"):
        aggregate([({"w": np.zeros(2)}, 0)])


@pytest.mark.parametrize(("tau", "expected"), [(0.5, 3.0), (0.0, 5.0), (1.0, 1.0)])
def test_soft_update(tau: float, expected: float) -> None:
    # θ ← τ·1 + (1 - τ)·5
    merged = soft_update({"w": np.ones(3)}, {"w": np.full(3, 5.0)}, tau)
    assert merged["w"].tolist() == [expected] * 3


def test_soft_update_works_in_float32_like_the_robots_always_have() -> None:
    # Prepare: float32 weights and a τ whose products round differently in float64.
    rng = np.random.default_rng(3)
    local = {"w": rng.normal(size=1000).astype(np.float32)}
    average = {"w": rng.normal(size=1000).astype(np.float32), "other": np.zeros(2, np.float32)}
    tau = 0.3

    # Execute
    merged = soft_update(local, average, tau)

    # Assert: the float32 formula bit for bit (names only ``average`` has are ignored), which
    # is not what a float64 detour gives.
    expected = tau * local["w"] + (1.0 - tau) * average["w"]
    detour = (tau * local["w"].astype(np.float64) + (1.0 - tau) * average["w"]).astype(np.float32)
    assert merged["w"].dtype == np.float32 and list(merged) == ["w"]
    assert np.array_equal(merged["w"], expected) and not np.array_equal(merged["w"], detour)


def test_soft_update_refuses_a_bad_tau_or_a_missing_name() -> None:
    with pytest.raises(ValueError, match="tau"):
        soft_update({"w": np.ones(1)}, {"w": np.ones(1)}, 1.5)
    with pytest.raises(ValueError, match="lacks"):
        soft_update({"w": np.ones(1), "v": np.ones(1)}, {"w": np.ones(1)}, 0.5)


@pytest.mark.parametrize("targets", ["soft_update", "copy_online"])
def test_the_robots_merge_is_this_soft_update(make_config: MakeConfig, targets: str) -> None:
    # Prepare: a robot's learner, a global model and the paper's τ.
    agent = DDPGAgent(make_config())
    rng = np.random.default_rng(0)
    before = agent.get_weights()
    target_before = module_arrays("critic", agent.target_critic)
    average = {k: (v + rng.normal(size=v.shape)).astype(np.float32) for k, v in before.items()}

    # Execute
    agent.merge_weights(average, tau=0.5, targets=targets)  # type: ignore[arg-type]

    # Assert: online networks (and, with 'soft_update', targets) hold soft_update's arrays.
    merged = agent.get_weights()
    expected = soft_update(before, average, 0.5)
    assert all(np.array_equal(merged[k], expected[k]) for k in expected)
    target_after = module_arrays("critic", agent.target_critic)
    if targets == "soft_update":
        target_expected = soft_update(target_before, average, 0.5)
    else:
        target_expected = {k: v for k, v in merged.items() if k.startswith("critic.")}
    assert all(np.array_equal(target_after[k], target_expected[k]) for k in target_expected)
