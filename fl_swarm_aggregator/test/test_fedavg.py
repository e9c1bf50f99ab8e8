from __future__ import annotations

import numpy as np
import pytest

from fl_swarm_aggregator.fedavg import aggregate, soft_update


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
