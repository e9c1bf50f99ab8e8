"""Weight averaging and the soft weight update, pure NumPy (the maths only).

Both ends of FLDDPG use this module: the server averages the round's uploads
(``fl_swarm_aggregator.strategies``) and every robot merges the average into its own networks
(:meth:`fl_swarm_agent.ddpg.DDPGAgent.merge_weights`). It lives in the learning library so the
robot side never imports the server.

``aggregate`` follows Flower's ``flwr.server.strategy.aggregate.aggregate``: a list of
``(weights, num_examples)`` results in, one averaged set of weights out, except that weights are
*named* tensors (``actor.fc1.weight`` ...) so a mismatch is caught by name, not by position.

The paper's FLDDPG averages with equal weights, θ_wa = (1/N) Σ θ_k (``weighted=False``); FedAvg
proper weights by the local sample count (``weighted=True``). The robot then applies the soft
weight update θ_i ← τθ_i + (1 - τ)θ_wa (:func:`soft_update`; τ = 0 is hard FedAvg).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

NamedArrays = Mapping[str, NDArray[np.floating]]


def aggregate(
    results: Sequence[tuple[NamedArrays, int]], *, weighted: bool = True
) -> dict[str, NDArray[np.float32]]:
    """Average named tensors; with ``weighted`` each result counts by its ``num_examples``.

    Accumulates in float64 and returns float32. Raises ``ValueError`` on an empty list, names
    or shapes that differ between results, or all-zero weights.
    """
    if not results:
        raise ValueError("nothing to aggregate")
    names = list(results[0][0])
    shapes = {name: np.shape(results[0][0][name]) for name in names}
    for index, (weights, _) in enumerate(results):
        if list(weights) != names and set(weights) != set(names):
            raise ValueError(f"result {index} has tensors {sorted(weights)}, expected {names}")
        for name in names:
            if np.shape(weights[name]) != shapes[name]:
                raise ValueError(
                    f"result {index}: {name} has shape {np.shape(weights[name])}, "
                    f"expected {shapes[name]}"
                )
    factors = np.array([float(n) if weighted else 1.0 for _, n in results], dtype=np.float64)
    if np.any(factors < 0) or factors.sum() <= 0:
        raise ValueError(f"weights must be >= 0 with a positive sum, got {factors.tolist()}")
    factors /= factors.sum()
    out: dict[str, NDArray[np.float32]] = {}
    for name in names:
        total = np.zeros(shapes[name], dtype=np.float64)
        for factor, (weights, _) in zip(factors, results, strict=True):
            total += factor * np.asarray(weights[name], dtype=np.float64)
        out[name] = total.astype(np.float32)
    return out


def soft_update(
    local: NamedArrays, average: NamedArrays, tau: float
) -> dict[str, NDArray[np.float32]]:
    """θ ← τθ_local + (1 - τ)θ_avg for every name of ``local`` (the paper's soft weight update).

    Computed in the tensors' own precision (float32 for network weights, as the robots have
    always merged: a float64 detour would move the last bit of some weights and with it every
    recorded run) and returned as float32. ``average`` may hold names ``local`` lacks.
    """
    if not 0.0 <= tau <= 1.0:
        raise ValueError(f"tau must be in [0, 1], got {tau}")
    missing = sorted(set(local) - set(average))
    if missing:
        raise ValueError(f"average lacks {missing}")
    return {
        name: np.asarray(
            tau * np.asarray(value) + (1.0 - tau) * np.asarray(average[name]), dtype=np.float32
        )
        for name, value in local.items()
    }
