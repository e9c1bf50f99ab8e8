"""``ddpg.precision``: what ``auto`` picks, that bfloat16 really trains in bfloat16, and that what
leaves a bfloat16 robot (upload, checkpoint, merge) is the same float32 as a float32 robot's."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from fl_swarm_agent.checkpoint import checkpoint_name
from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.fedavg import aggregate, soft_update
from fl_swarm_agent.precision import cpu_flags, resolve_precision
from fl_swarm_msgs_py import wire

AVX2_ONLY = frozenset({"fpu", "sse2", "avx", "avx2", "fma"})
SAPPHIRE_RAPIDS = AVX2_ONLY | {"avx512f", "avx512bw", "avx512_bf16", "amx_bf16", "amx_tile"}


@pytest.fixture(autouse=True)
def one_thread() -> None:
    torch.set_num_threads(1)


Filled = Callable[..., DDPGAgent]


@pytest.fixture
def filled(make_config: Callable[..., AgentConfig]) -> Filled:
    """``filled(precision, robot_id=0)``: a small agent whose replay holds 256 transitions."""

    def make(precision: str, *, robot_id: int = 0) -> DDPGAgent:
        config = make_config(ddpg={"precision": precision, "batch_size": 64})
        return _with_experience(DDPGAgent(config, robot_id=robot_id))

    return make


def _with_experience(agent: DDPGAgent) -> DDPGAgent:
    rng = np.random.default_rng(7)  # the same transitions for every agent
    n = 256
    agent.add_experience(
        {
            "obs": rng.uniform(size=(n, 26)).astype(np.float32),
            "action": rng.uniform(size=(n, 2)).astype(np.float32),
            "reward": rng.normal(size=n).astype(np.float32),
            "next_obs": rng.uniform(size=(n, 26)).astype(np.float32),
            "done": (rng.random(n) < 0.05).astype(np.float32),
        }
    )
    return agent


def test_auto_is_bfloat16_only_where_the_cpu_multiplies_it() -> None:
    assert resolve_precision("auto", AVX2_ONLY) == "float32"
    assert resolve_precision("auto", SAPPHIRE_RAPIDS) == "bfloat16"
    assert resolve_precision("auto", AVX2_ONLY | {"avx512f", "avx512bw"}) == "float32"
    assert resolve_precision("bfloat16", AVX2_ONLY) == "bfloat16"  # asked for: obeyed
    assert resolve_precision("float32", SAPPHIRE_RAPIDS) == "float32"


def test_cpu_flags_are_read_from_cpuinfo(tmp_path: Path) -> None:
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nflags\t\t: fpu avx2 avx512_bf16\nbugs\t: none\n")
    assert cpu_flags(cpuinfo) == {"fpu", "avx2", "avx512_bf16"}
    assert cpu_flags(tmp_path / "absent") == frozenset()


@pytest.mark.parametrize("actor_gradient", ["chain", "inverting"])
def test_bfloat16_training_rounds_the_matmuls_but_keeps_float32_state(
    filled: Filled, actor_gradient: str
) -> None:
    # Prepare: two robots with the same weights and batch, one per precision.
    agents = {p: filled(p) for p in ("float32", "bfloat16")}
    for agent in agents.values():
        agent.config.ddpg.actor_gradient = actor_gradient  # type: ignore[assignment]
    batch = agents["float32"].replay.sample(64, np.random.default_rng(0))

    # Execute
    losses = {p: agent.train_on_batch(batch) for p, agent in agents.items()}

    # Assert: bfloat16 keeps ~3 significant digits, so the losses differ, but only in rounding;
    # everything the learner keeps is float32.
    f32, bf16 = losses["float32"], losses["bfloat16"]
    assert f32["critic_loss"] != bf16["critic_loss"]
    assert bf16["critic_loss"] == pytest.approx(f32["critic_loss"], rel=0.05)
    assert bf16["q_mean"] == pytest.approx(f32["q_mean"], rel=0.05, abs=1e-3)
    agent = agents["bfloat16"]
    modules = (agent.actor, agent.critic, agent.target_actor, agent.target_critic)
    assert all(p.dtype == torch.float32 for m in modules for p in m.state_dict().values())
    for optimizer in (agent.actor_optimizer, agent.critic_optimizer):
        moments = [v for s in optimizer.state.values() for v in s.values()]
        assert moments and all(m.dtype == torch.float32 for m in moments)


def test_a_bfloat16_robots_upload_decodes_and_averages_with_a_float32_robots(
    filled: Filled,
) -> None:
    # Prepare: two robots of one swarm trained a few steps, one in each precision.
    robots = [filled("bfloat16", robot_id=0), filled("float32", robot_id=1)]
    for robot in robots:
        for _ in range(3):
            robot.train_on_batch(robot.replay.sample(64, robot.rng))
    uploads = [
        wire.encode(
            wire.ModelUpload(
                robot_id=r.robot_id,
                round=1,
                strategy="flddpg",
                tensors=r.get_weights(),
                num_samples=len(r.replay),
                metrics={},
            )
        )
        for r in robots
    ]

    # Execute: what the aggregator does with the bytes, then the robots' soft update.
    spec = wire.tensor_spec(robots[1].get_weights())
    decoded = [wire.decode(u, expected_tensors=spec) for u in uploads]
    average = aggregate([(m.tensors, m.num_samples) for m in decoded])  # type: ignore[union-attr]
    before = [r.get_weights() for r in robots]
    for robot in robots:
        robot.merge_weights(average, tau=0.5)

    # Assert: the bf16 robot's tensors travel bit for bit, and both merge the same way.
    for message, robot_before in zip(decoded, before, strict=True):
        for name, array in robot_before.items():
            assert np.array_equal(message.tensors[name], array)  # type: ignore[union-attr]
    expected_mean = {k: (before[0][k] + before[1][k]) / 2 for k in before[0]}
    for name in expected_mean:
        assert np.allclose(average[name], expected_mean[name], rtol=1e-6, atol=1e-7)
    for robot, robot_before in zip(robots, before, strict=True):
        expected = soft_update(robot_before, average, 0.5)
        after = robot.get_weights()
        assert all(np.array_equal(after[k], expected[k]) for k in expected)


def test_a_bfloat16_checkpoint_resumes_in_float32(filled: Filled, tmp_path: Path) -> None:
    # Prepare
    trained = filled("bfloat16")
    for _ in range(3):
        trained.train_on_batch(trained.replay.sample(64, trained.rng))
    path = tmp_path / checkpoint_name(0, 1, trained.steps)
    trained.save(str(path))

    # Execute
    resumed = filled("float32")
    resumed.load(str(path), restore_global_rng=False)

    # Assert: the same weights and Adam moments; the resumed robot runs its own kernels.
    assert all(
        np.array_equal(a, b)
        for a, b in zip(trained.get_weights().values(), resumed.get_weights().values(), strict=True)
    )
    assert resumed.precision == "float32"
    assert resumed.critic_optimizer.param_groups[0]["fused"] is True
    for name in ("actor_optimizer", "critic_optimizer"):
        saved, loaded = getattr(trained, name).state, getattr(resumed, name).state
        for p_saved, p_loaded in zip(saved.values(), loaded.values(), strict=True):
            assert torch.equal(p_saved["exp_avg_sq"], p_loaded["exp_avg_sq"])


def test_a_checkpoint_of_the_unfused_adam_loads_into_the_fused_one(
    filled: Filled, tmp_path: Path
) -> None:
    # Prepare: a checkpoint written by the previous build (stock Adam, fused unset).
    old = filled("float32")
    old.critic_optimizer = torch.optim.Adam(old.critic.parameters(), lr=1e-3)
    old.actor_optimizer = torch.optim.Adam(old.actor.parameters(), lr=1e-3)
    old.train_on_batch(old.replay.sample(64, old.rng))
    path = tmp_path / checkpoint_name(0, 1, 0)
    old.save(str(path))

    # Execute
    new = filled("float32")
    new.load(str(path), restore_global_rng=False)
    new.train_on_batch(new.replay.sample(64, new.rng))

    # Assert
    assert all(g["fused"] is True for g in new.critic_optimizer.param_groups)
    assert all(g["fused"] is True for g in new.actor_optimizer.param_groups)
