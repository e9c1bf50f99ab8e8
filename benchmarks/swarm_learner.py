"""DDPG updates of N robots of one process together, on stacked weights (batched matmuls).

:class:`SwarmLearner` wraps N :class:`~fl_swarm_agent.ddpg.DDPGAgent` objects built from one
configuration. It stacks their actor, critic and target weights into (N, ...) tensors and makes
every agent's own parameters views of its slice (shared storage), so ``agent.act``,
``agent.get_weights`` / ``set_weights`` / ``merge_weights`` and the strategies keep working on the
agents unchanged. Replay buffers, random generators, exploration and counters stay per agent.

One :meth:`SwarmLearner.update` call replaces ``agent.update()`` for every agent: each due agent
samples its own mini-batch with its own generator (exactly as ``agent.update`` would), and one
forward/backward pass over (N, B, ...) with ``torch.baddbmm`` trains all of them. The loss is the
sum of the per-robot losses, so each robot's gradient is its own; Adam is applied per element
with per-robot step counts (the same formula as ``torch.optim.Adam``), masked to the robots that
were due. The result equals N independent learners within float rounding (a test checks it).

Measured (benchmarks/bench_learning.py, one core): at the paper's sizes (512-512, batch 256/512)
the update is FLOP-bound and batching is *not* faster (the batched matmuls run at the same
GFLOP/s as per-robot ones, and elementwise work on the 4x larger activations falls out of cache);
with small networks (64-64) it is ~1.8x faster because per-call overhead dominates there. So the
shipped runners update robots one by one (``agent.update()``) and this lives with the benchmark
that measures it; ``tests/test_swarm_learner.py`` checks it still equals independent learners.

While a SwarmLearner drives the agents, it holds the Adam moments; call
:meth:`SwarmLearner.sync_optimizers_to_agents` before ``agent.save`` so a checkpoint is complete.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from fl_swarm_agent.ddpg import DDPGAgent, saturation_penalty, td_target
from fl_swarm_agent.networks import squash_to_bounds

_LAYERS = ("fc1", "fc2", "fc_out")


def _linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """(N, B, in) @ (N, out, in)^T + (N, out) → (N, B, out)."""
    return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))


def _stack_into(modules: Sequence[nn.Module], requires_grad: bool) -> list[torch.Tensor]:
    """Stack the parameters of ``modules`` (same architecture) and re-point every module's
    parameters at its slice; returns the stacked leaves in ``parameters()`` order."""
    stacked = []
    per_module = [list(m.named_parameters()) for m in modules]
    for index, (name, _) in enumerate(per_module[0]):
        leaf = torch.stack([params[index][1].detach() for params in per_module]).contiguous()
        leaf.requires_grad_(requires_grad)
        for robot, module in enumerate(modules):
            owner: nn.Module = module
            *path, attr = name.split(".")
            for part in path:
                owner = getattr(owner, part)
            setattr(owner, attr, nn.Parameter(leaf.detach()[robot], requires_grad=False))
        stacked.append(leaf)
    return stacked


class SwarmLearner:
    """Trains the DDPG networks of several agents of one process in one batched pass."""

    def __init__(self, agents: Sequence[DDPGAgent]) -> None:
        if not agents:
            raise ValueError("SwarmLearner needs at least one agent")
        first = agents[0].config
        for agent in agents[1:]:
            if agent.config.network != first.network or agent.config.ddpg != first.ddpg:
                raise ValueError("all agents of a SwarmLearner need the same network and ddpg")
        self.agents = list(agents)
        self.config = first
        self.n = len(agents)
        saved = [
            (a.actor_optimizer.state_dict()["state"], a.critic_optimizer.state_dict()["state"])
            for a in agents
        ]
        self.actor = _stack_into([a.actor for a in agents], True)
        self.critic = _stack_into([a.critic for a in agents], True)
        self.target_actor = _stack_into([a.target_actor for a in agents], False)
        self.target_critic = _stack_into([a.target_critic for a in agents], False)
        for agent in agents:
            # The agents' optimisers are idle while the swarm trains; point them at the new
            # parameter objects so sync_optimizers_to_agents() and checkpoints still work.
            for optimizer, module in (
                (agent.actor_optimizer, agent.actor),
                (agent.critic_optimizer, agent.critic),
            ):
                optimizer.param_groups[0]["params"] = list(module.parameters())
                optimizer.state.clear()
        actor0 = agents[0].actor
        self.bounds = (actor0.sigmoid_mask, actor0.action_low, actor0.action_high)
        self.actor_state = self._adam_state(self.actor)
        self.critic_state = self._adam_state(self.critic)
        self.actor_steps = torch.zeros(self.n, dtype=torch.float64)
        self.critic_steps = torch.zeros(self.n, dtype=torch.float64)
        self._import_optimizer_state(saved)

    @staticmethod
    def _adam_state(params: list[torch.Tensor]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [(torch.zeros_like(p), torch.zeros_like(p)) for p in params]

    def _import_optimizer_state(self, saved: list[tuple[dict[int, Any], dict[int, Any]]]) -> None:
        """Take over existing Adam moments of the agents (e.g. after a checkpoint load)."""
        for robot, (actor_saved, critic_saved) in enumerate(saved):
            for optimizer_state, state, steps in (
                (actor_saved, self.actor_state, self.actor_steps),
                (critic_saved, self.critic_state, self.critic_steps),
            ):
                for index, (m, v) in enumerate(state):
                    if index in optimizer_state:
                        m[robot].copy_(optimizer_state[index]["exp_avg"])
                        v[robot].copy_(optimizer_state[index]["exp_avg_sq"])
                        steps[robot] = float(optimizer_state[index]["step"])

    # -- batched networks ----------------------------------------------------------------------

    def actor_forward(self, params: Sequence[torch.Tensor], obs: torch.Tensor) -> torch.Tensor:
        return squash_to_bounds(self.actor_pre_activation(params, obs), *self.bounds)

    @staticmethod
    def actor_pre_activation(params: Sequence[torch.Tensor], obs: torch.Tensor) -> torch.Tensor:
        w1, b1, w2, b2, w3, b3 = params
        x = torch.relu(_linear(obs, w1, b1))
        x = torch.relu(_linear(x, w2, b2))
        return _linear(x, w3, b3)

    @staticmethod
    def critic_forward(
        params: Sequence[torch.Tensor], obs: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        w1, b1, w2, b2, w3, b3 = params
        x = torch.relu(_linear(obs, w1, b1))
        x = torch.relu(_linear(torch.cat([x, action], dim=-1), w2, b2))
        return _linear(x, w3, b3)

    # -- schedule ------------------------------------------------------------------------------

    def update(self) -> list[dict[str, float] | None]:
        """``agent.update()`` for every agent, trained together; per-agent losses or None."""
        ddpg = self.config.ddpg
        due = [agent.update_due() for agent in self.agents]
        losses: list[dict[str, float] | None] = [None] * self.n
        if any(due):
            for agent, is_due in zip(self.agents, due, strict=True):
                if is_due:
                    agent._last_train_step = agent.steps
            for _ in range(ddpg.gradient_steps):
                step_losses = self.train_step(due)
                for robot, is_due in enumerate(due):
                    if is_due:
                        losses[robot] = step_losses[robot]
                if ddpg.target_update == "polyak":
                    self._polyak(due, ddpg.polyak_tau)
        if ddpg.target_update == "hard":
            copy = [
                agent.steps > 0
                and agent.steps % ddpg.target_update_every == 0
                and agent._last_target_step != agent.steps
                for agent in self.agents
            ]
            for robot, (agent, is_due) in enumerate(zip(self.agents, copy, strict=True)):
                if is_due:
                    agent._last_target_step = agent.steps
                    with torch.no_grad():
                        for target, online in zip(
                            self.target_actor + self.target_critic,
                            self.actor + self.critic,
                            strict=True,
                        ):
                            target[robot].copy_(online[robot])
        return losses

    def train_step(self, due: Sequence[bool]) -> list[dict[str, float]]:
        """One critic and one actor step for the robots flagged in ``due``."""
        ddpg = self.config.ddpg
        net = self.config.network
        batches = [
            agent.replay.sample(ddpg.batch_size, agent.rng) if is_due else None
            for agent, is_due in zip(self.agents, due, strict=True)
        ]
        b = ddpg.batch_size

        def stack(field: str, width: int) -> torch.Tensor:
            rows = [
                getattr(batch, field).reshape(b, width)
                if batch is not None
                else np.zeros((b, width), np.float32)
                for batch in batches
            ]
            return torch.from_numpy(np.stack(rows))

        obs = stack("obs", net.obs_dim)
        action = stack("action", net.action_dim)
        reward = stack("reward", 1)
        next_obs = stack("next_obs", net.obs_dim)
        done = stack("done", 1)
        mask = torch.tensor(due, dtype=torch.float32)

        with torch.no_grad():
            next_q = self.critic_forward(
                self.target_critic, next_obs, self.actor_forward(self.target_actor, next_obs)
            )
            y = td_target(reward, done, next_q, ddpg.gamma)
        q = self.critic_forward(self.critic, obs, action)
        critic_losses = ((q - y) ** 2).mean(dim=(1, 2))
        critic_grads = torch.autograd.grad((critic_losses * mask).sum(), self.critic)
        self._adam(
            self.critic, critic_grads, self.critic_state, self.critic_steps, due, ddpg.critic_lr
        )

        frozen = [p.detach() for p in self.critic]
        pre = self.actor_pre_activation(self.actor, obs)
        actor_losses = -self.critic_forward(frozen, obs, squash_to_bounds(pre, *self.bounds)).mean(
            dim=(1, 2)
        )
        if ddpg.actor_preactivation_penalty > 0.0:
            actor_losses = actor_losses + saturation_penalty(pre, ddpg.actor_preactivation_penalty)
        actor_grads = torch.autograd.grad((actor_losses * mask).sum(), self.actor)
        self._adam(self.actor, actor_grads, self.actor_state, self.actor_steps, due, ddpg.actor_lr)

        out = []
        q_mean = q.detach().mean(dim=(1, 2))
        critic_losses, actor_losses = critic_losses.detach(), actor_losses.detach()
        for robot, agent in enumerate(self.agents):
            if due[robot]:
                agent.updates += 1
            out.append(
                {
                    "critic_loss": float(critic_losses[robot]),
                    "actor_loss": float(actor_losses[robot]),
                    "q_mean": float(q_mean[robot]),
                }
            )
        return out

    @torch.no_grad()
    def _adam(
        self,
        params: list[torch.Tensor],
        grads: Sequence[torch.Tensor],
        state: list[tuple[torch.Tensor, torch.Tensor]],
        steps: torch.Tensor,
        due: Sequence[bool],
        lr: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        """torch.optim.Adam's update, per robot, only for the robots that are due."""
        beta1, beta2 = betas
        for robot, is_due in enumerate(due):
            if not is_due:
                continue
            steps[robot] += 1
            step = float(steps[robot])
            bias1 = 1.0 - beta1**step
            bias2_sqrt = (1.0 - beta2**step) ** 0.5
            for param, grad, (m, v) in zip(params, grads, state, strict=True):
                g = grad[robot]
                m[robot].lerp_(g, 1.0 - beta1)
                v[robot].mul_(beta2).addcmul_(g, g, value=1.0 - beta2)
                denom = (v[robot].sqrt() / bias2_sqrt).add_(eps)
                param[robot].addcdiv_(m[robot], denom, value=-lr / bias1)

    @torch.no_grad()
    def _polyak(self, due: Sequence[bool], tau: float) -> None:
        for robot, is_due in enumerate(due):
            if is_due:
                for target, online in zip(
                    self.target_actor + self.target_critic, self.actor + self.critic, strict=True
                ):
                    target[robot].mul_(1.0 - tau).add_(online[robot], alpha=tau)

    def sync_optimizers_to_agents(self) -> None:
        """Write the swarm's Adam moments into each agent's own optimiser (for checkpoints)."""
        for robot, agent in enumerate(self.agents):
            for optimizer, module, state, steps in (
                (agent.actor_optimizer, agent.actor, self.actor_state, self.actor_steps),
                (agent.critic_optimizer, agent.critic, self.critic_state, self.critic_steps),
            ):
                if steps[robot] == 0:
                    continue
                for param, (m, v) in zip(module.parameters(), state, strict=True):
                    optimizer.state[param] = {
                        "step": torch.tensor(float(steps[robot])),
                        "exp_avg": m[robot].clone(),
                        "exp_avg_sq": v[robot].clone(),
                    }
