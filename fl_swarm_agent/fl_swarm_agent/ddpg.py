"""DDPG learner of one robot, shaped for callback-driven use (no environment loop inside).

A ROS node (or an in-process runner) calls, once per control step::

    action = agent.act(observation, explore=True)      # on a scan/pose callback
    agent.observe(Transition(obs, action, r, next_obs, terminated, truncated))
    losses = agent.update()                            # trains only when due, else None

Training happens every ``ddpg.train_every`` observed steps (t_train) and the target networks are
updated every ``ddpg.target_update_every`` steps (t_target, a hard copy as in the paper's
algorithm, or a Polyak step with ``ddpg.polyak_tau``). The TD target is
``y = r + γ (1 - done) Q'(s', π'(s'))`` where ``done`` is 1 only for terminal transitions (goal or
collision); a time-limit end (truncation) still bootstraps. The authors' public code bootstraps
through terminal states; this learner does not.

``ddpg.algorithm: td3`` turns the learner into TD3 (Fujimoto et al. 2018): the critic is a
:class:`~fl_swarm_agent.networks.TwinCritic`, the target is
``y = r + γ (1 - done) min(Q1', Q2')(s', clip(π'(s') + ε, low, high))`` with ε Gaussian,
``ddpg.target_noise`` × half the action range, clipped at ``ddpg.target_noise_clip`` × the same,
both critics regress on it, and the actor (and, with Polyak targets, the targets) step once every
``ddpg.policy_delay`` critic steps. ε is drawn from the robot's own generator, so a run is
deterministic and a checkpoint resumes it exactly.

:meth:`DDPGAgent.get_weights` returns the federated payload: named float32 arrays
``actor.<state_dict key>`` and ``critic.<state_dict key>`` (TD3: ``critic.q1.*`` and
``critic.q2.*``, so a TD3 payload is about 1.5 times a DDPG one).

``ddpg.precision`` (:mod:`fl_swarm_agent.precision`) sets what the training matmuls run in;
weights, Adam moments, targets and the TD target stay float32 either way, so a bfloat16 robot's
upload, checkpoint and merge are the same as a float32 robot's. Acting stays float32: one
observation at a time is bound by per-call overhead, not by multiplies.
"""

from __future__ import annotations

import copy
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from fl_swarm_agent.checkpoint import load_agent, save_agent
from fl_swarm_agent.config import AgentConfig, TargetMergePolicy
from fl_swarm_agent.fedavg import soft_update
from fl_swarm_agent.networks import Actor, TwinCritic, make_critic
from fl_swarm_agent.noise import make_exploration
from fl_swarm_agent.precision import compute_context, resolve_precision
from fl_swarm_agent.replay_buffer import Batch, ReplayBuffer, Transition

NETWORK_PREFIXES = ("actor", "critic")


def robot_seed(base_seed: int, robot_id: int) -> int:
    """One seed per robot: base seed + robot id."""
    return base_seed + robot_id


def module_arrays(prefix: str, module: nn.Module) -> OrderedDict[str, NDArray[np.float32]]:
    """``{prefix.key: float32 array}`` copies of a module's state_dict."""
    return OrderedDict(
        (f"{prefix}.{key}", value.detach().cpu().numpy().astype(np.float32, copy=True))
        for key, value in module.state_dict().items()
    )


def load_module_arrays(
    prefix: str, module: nn.Module, arrays: Mapping[str, NDArray[np.floating]]
) -> None:
    """Copy ``prefix.key`` arrays into ``module``; names and shapes must match exactly."""
    state = module.state_dict()
    expected = {f"{prefix}.{k}" for k in state}
    given = {k for k in arrays if k.startswith(prefix + ".")}
    if given != expected:
        missing = sorted(expected - given)
        extra = sorted(given - expected)
        raise ValueError(f"{prefix} weights mismatch: missing {missing}, unexpected {extra}")
    with torch.no_grad():
        for key, tensor in state.items():
            value = np.asarray(arrays[f"{prefix}.{key}"])
            if tuple(value.shape) != tuple(tensor.shape):
                raise ValueError(
                    f"{prefix}.{key} has shape {tuple(value.shape)}, expected {tuple(tensor.shape)}"
                )
            tensor.copy_(torch.from_numpy(np.ascontiguousarray(value, dtype=np.float32)))


@torch.no_grad()
def hard_update(target: nn.Module, source: nn.Module) -> None:
    """θ' ← θ (parameters and buffers)."""
    target.load_state_dict(source.state_dict())


@torch.no_grad()
def polyak_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """θ' ← τθ + (1 - τ)θ' for parameters; buffers are copied."""
    for t, s in zip(target.parameters(), source.parameters(), strict=True):
        t.mul_(1.0 - tau).add_(s, alpha=tau)
    for tb, sb in zip(target.buffers(), source.buffers(), strict=True):
        tb.copy_(sb)


def td_target(
    reward: torch.Tensor, done: torch.Tensor, next_q: torch.Tensor, gamma: float
) -> torch.Tensor:
    """y = r + γ(1 - done)Q'(s', π'(s')); ``done`` is 1 for terminal transitions only."""
    return reward + gamma * (1.0 - done) * next_q


def saturation_penalty(pre: torch.Tensor, weight: float) -> torch.Tensor:
    """weight · mean(pre²) over the last two dims of the actor's pre-squash outputs.

    Without it the sigmoid v head can drift to pre ≈ -50, where its gradient is ~e^-50: the
    robot stands still for good whatever the critic learns (measured: docs/experiments.md,
    "Beyond the paper")."""
    return weight * (pre**2).mean(dim=(-2, -1))


def inverting_gradient(
    dq_da: torch.Tensor, action: torch.Tensor, low: torch.Tensor, high: torch.Tensor
) -> torch.Tensor:
    """The actor loss's gradient at the heads' pre-activations, with each head's slope replaced
    by the room its action has left towards the bound the critic pushes it to ("inverting
    gradients", Hausknecht & Stone 2016, for squashed heads).

    Through a saturated sigmoid the chain rule passes ~e^-|pre| of dQ/da, so a robot whose critic
    asks for more speed can stay at v_min for good (measured: docs/experiments.md, "Beyond the
    paper"). Here the step towards the bound shrinks only as the action nears it, and a step
    away from a bound is never damped by how far the head is saturated."""
    span = high - low
    room = torch.where(dq_da > 0, (high - action) / span, (action - low) / span)
    return -dq_da * span * room


def adam(module: nn.Module, lr: float) -> torch.optim.Adam:
    """Adam with its fused kernel: one pass over each tensor instead of a dozen elementwise ops
    (what that buys per update: ``benchmarks/bench_learning.py``)."""
    return torch.optim.Adam(module.parameters(), lr=lr, fused=True)


class DDPGAgent:
    """Actor, critic, their targets, Adam optimisers, a local replay buffer and exploration."""

    def __init__(self, config: AgentConfig, *, robot_id: int = 0) -> None:
        self.config = config
        self.robot_id = robot_id
        self.seed = robot_seed(config.seed, robot_id)
        self.rng = np.random.default_rng(self.seed)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self.actor = Actor.from_config(config.network)
            self.critic = make_critic(config.network, config.ddpg.algorithm)
        self.target_actor = copy.deepcopy(self.actor)
        self.target_critic = copy.deepcopy(self.critic)
        for module in (self.target_actor, self.target_critic):
            module.requires_grad_(False)
        self.actor_optimizer = adam(self.actor, config.ddpg.actor_lr)
        self.critic_optimizer = adam(self.critic, config.ddpg.critic_lr)
        self.precision = resolve_precision(config.ddpg.precision)
        """What the training matmuls run in: ``ddpg.precision`` resolved for this CPU."""
        self.replay = ReplayBuffer(
            capacity=config.replay.capacity,
            obs_dim=config.network.obs_dim,
            action_dim=config.network.action_dim,
        )
        low = np.asarray(config.network.action_low, dtype=np.float64)
        high = np.asarray(config.network.action_high, dtype=np.float64)
        self.exploration = make_exploration(config.exploration, low, high)
        self.steps = 0
        """Transitions observed from this robot's own environment."""
        self.updates = 0
        """Gradient steps taken."""
        self.episodes = 0
        """Episodes ended (terminated or truncated)."""
        self._last_train_step = -1
        self._last_target_step = -1

    # -- acting --------------------------------------------------------------------------------

    @torch.no_grad()
    def policy(self, observation: NDArray[np.floating]) -> NDArray[np.float64]:
        """π(s) for one (obs_dim,) observation, no exploration."""
        obs = torch.as_tensor(np.asarray(observation, dtype=np.float32)).unsqueeze(0)
        return np.asarray(self.actor(obs).squeeze(0).numpy(), dtype=np.float64)

    def act(self, observation: NDArray[np.floating], explore: bool = True) -> NDArray[np.float64]:
        """The (action_dim,) action for ``observation``; exploration only when ``explore``."""
        action = self.policy(observation)
        if explore:
            action = self.exploration.perturb(action, self.rng)
        return action

    # -- learning ------------------------------------------------------------------------------

    def observe(self, transition: Transition) -> None:
        """Store a transition of this robot and advance the step counter."""
        self.replay.add(transition)
        self.steps += 1
        if transition.terminated or transition.truncated:
            self.episodes += 1
            self.exploration.reset()

    def add_experience(self, arrays: Mapping[str, NDArray[np.floating]]) -> int:
        """Store transitions from elsewhere (shared experience); the step counter is unchanged."""
        return self.replay.add_batch(arrays)

    def advance(self, steps: int) -> int:
        """Run the training schedule for ``steps`` environment steps observed elsewhere (the
        SNDDPG server learns from transitions other robots collected); returns updates taken."""
        before = self.updates
        for _ in range(steps):
            self.steps += 1
            self.update()
        return self.updates - before

    def can_train(self) -> bool:
        ddpg = self.config.ddpg
        return len(self.replay) >= max(ddpg.learning_starts, 1)

    def update_due(self) -> bool:
        """True when :meth:`update` would take a gradient step now."""
        ddpg = self.config.ddpg
        return (
            self.steps > 0
            and self.steps % ddpg.train_every == 0
            and self._last_train_step != self.steps
            and self.can_train()
        )

    def update(self) -> dict[str, float] | None:
        """Train if due (every t_train steps) and update targets if due; losses or None."""
        ddpg = self.config.ddpg
        losses: dict[str, float] | None = None
        if self.update_due():
            self._last_train_step = self.steps
            for _ in range(ddpg.gradient_steps):
                batch = self.replay.sample(ddpg.batch_size, self.rng)
                losses = self.train_on_batch(batch)
        if (
            ddpg.target_update == "hard"
            and self.steps > 0
            and self.steps % ddpg.target_update_every == 0
            and self._last_target_step != self.steps
        ):
            self._last_target_step = self.steps
            self.hard_update_targets()
        return losses

    def train_on_batch(self, batch: Batch) -> dict[str, float]:
        """One critic gradient step on ``batch`` and, when due, one actor step (DDPG: always;
        TD3: every ``ddpg.policy_delay`` critic steps); the losses of the steps taken."""
        ddpg = self.config.ddpg
        obs = torch.from_numpy(batch.obs)
        action = torch.from_numpy(batch.action)
        reward = torch.from_numpy(batch.reward).unsqueeze(-1)
        next_obs = torch.from_numpy(batch.next_obs)
        done = torch.from_numpy(batch.done).unsqueeze(-1)
        with torch.no_grad():
            y = td_target(reward, done, self.target_q(next_obs), ddpg.gamma)
        with compute_context(self.precision):
            values = self.critic_values(obs, action)
        q = values[0]
        critic_loss = torch.stack([torch.nn.functional.mse_loss(v, y) for v in values]).sum()
        self.critic_optimizer.zero_grad(set_to_none=True)
        torch.autograd.backward(critic_loss)
        self.critic_optimizer.step()
        self.updates += 1
        losses = {"critic_loss": float(critic_loss.item()), "q_mean": float(q.mean().item())}
        if self.actor_due():
            losses["actor_loss"] = self.actor_step(obs)
            if ddpg.target_update == "polyak":
                self.polyak_targets(ddpg.polyak_tau)
        return losses

    def target_q(self, next_obs: torch.Tensor) -> torch.Tensor:
        """Q'(s', π'(s')) (DDPG) or min(Q1', Q2')(s', smoothed π'(s')) (TD3), float32."""
        with compute_context(self.precision):
            next_action = self.target_actor(next_obs)
            if isinstance(self.target_critic, TwinCritic):
                smoothed = self.smoothed_target_action(next_action.float())
                next_q = self.target_critic.minimum(next_obs, smoothed)
            else:
                next_q = self.target_critic(next_obs, next_action)
        return next_q.float()

    def critic_values(self, obs: torch.Tensor, action: torch.Tensor) -> list[torch.Tensor]:
        """Q(s, a) of each critic the loss regresses (one, or TD3's two), float32."""
        if isinstance(self.critic, TwinCritic):
            return [value.float() for value in self.critic.pair(obs, action)]
        return [self.critic(obs, action).float()]

    def actor_due(self) -> bool:
        """After the critic step just taken: DDPG steps the actor every time, TD3 every
        ``ddpg.policy_delay`` critic steps (the critic settles before the actor climbs it)."""
        delay = self.config.ddpg.policy_delay if self.config.ddpg.algorithm == "td3" else 1
        return self.updates % delay == 0

    def smoothed_target_action(self, action: torch.Tensor) -> torch.Tensor:
        """TD3's target policy smoothing: π'(s') + clipped Gaussian noise, within the bounds."""
        ddpg = self.config.ddpg
        low, high = self.actor.action_low, self.actor.action_high
        half_range = (high - low) / 2.0
        unit = torch.from_numpy(self.rng.standard_normal(tuple(action.shape), dtype=np.float32))
        noise = (unit * ddpg.target_noise).clamp(-ddpg.target_noise_clip, ddpg.target_noise_clip)
        return torch.clamp(action + noise * half_range, low, high)

    def actor_step(self, obs: torch.Tensor) -> float:
        """One actor gradient step on ``obs`` (``ddpg.actor_gradient``); the loss, -Q (+ the
        pre-activation penalty)."""
        ddpg = self.config.ddpg
        # The critic is a constant in the actor's loss: no gradients for its weights (saves a
        # third of the critic's backward pass; the critic step zeroes them anyway).
        self.critic.requires_grad_(False)
        try:
            with compute_context(self.precision):
                pre = self.actor.pre_activation(obs)
            pre = pre.float()  # heads, penalty and inverted gradient in float32
            penalty = (
                saturation_penalty(pre, ddpg.actor_preactivation_penalty)
                if ddpg.actor_preactivation_penalty > 0.0
                else torch.zeros(())
            )
            self.actor_optimizer.zero_grad(set_to_none=True)
            if ddpg.actor_gradient == "inverting":
                action = self.actor.squash(pre).detach().requires_grad_(True)
                with compute_context(self.precision):
                    q = self.critic(obs, action).float().mean()
                (dq_da,) = torch.autograd.grad(q, action)
                grad = inverting_gradient(
                    dq_da, action, self.actor.action_low, self.actor.action_high
                )
                outputs, grads = [pre], [grad]
                if penalty.requires_grad:
                    outputs, grads = [pre, penalty], [grad, torch.ones(())]
                torch.autograd.backward(outputs, grads)
                actor_loss = float(-q.item() + penalty.item())
            else:
                with compute_context(self.precision):
                    q = self.critic(obs, self.actor.squash(pre)).float().mean()
                loss = -q + penalty
                torch.autograd.backward(loss)
                actor_loss = float(loss.item())
        finally:
            self.critic.requires_grad_(True)
        self.actor_optimizer.step()
        return actor_loss

    def hard_update_targets(self) -> None:
        hard_update(self.target_actor, self.actor)
        hard_update(self.target_critic, self.critic)

    def polyak_targets(self, tau: float) -> None:
        polyak_update(self.target_actor, self.actor, tau)
        polyak_update(self.target_critic, self.critic, tau)

    # -- federated payload ---------------------------------------------------------------------

    def get_weights(self) -> OrderedDict[str, NDArray[np.float32]]:
        """Named float32 copies: ``actor.<key>`` then ``critic.<key>`` (the federated payload)."""
        weights = module_arrays("actor", self.actor)
        weights.update(module_arrays("critic", self.critic))
        return weights

    def get_actor_weights(self) -> OrderedDict[str, NDArray[np.float32]]:
        return module_arrays("actor", self.actor)

    def set_weights(
        self, weights: Mapping[str, NDArray[np.floating]], *, targets_too: bool = False
    ) -> None:
        """Load ``actor.*`` and/or ``critic.*`` arrays (a prefix absent from ``weights`` is
        left alone); with ``targets_too`` the targets get the same values."""
        for prefix, module, target in self._networks():
            if any(k.startswith(prefix + ".") for k in weights):
                load_module_arrays(prefix, module, weights)
                if targets_too:
                    hard_update(target, module)

    def merge_weights(
        self,
        average: Mapping[str, NDArray[np.floating]],
        *,
        tau: float,
        targets: TargetMergePolicy = "soft_update",
    ) -> None:
        """Soft weight update θ ← τθ + (1 - τ)θ_avg (:func:`~fl_swarm_agent.fedavg.soft_update`)
        for every network present in ``average``.

        ``targets``: 'soft_update' applies the same map to the target network (so the lag
        θ' - θ shrinks by τ and targets stay consistent with the merged critic), 'copy_online'
        sets θ' ← θ_new, 'keep' leaves targets. Optimiser moments stay local.
        """
        for prefix, module, target in self._networks():
            if not any(k.startswith(prefix + ".") for k in average):
                continue
            mine = module_arrays(prefix, module)
            if set(mine) != {k for k in average if k.startswith(prefix + ".")}:
                raise ValueError(f"averaged {prefix} weights do not match this agent's names")
            merged = soft_update(mine, average, tau)
            if targets == "soft_update":
                load_module_arrays(
                    prefix, target, soft_update(module_arrays(prefix, target), average, tau)
                )
            load_module_arrays(prefix, module, merged)
            if targets == "copy_online":
                hard_update(target, module)

    def _networks(self) -> list[tuple[str, nn.Module, nn.Module]]:
        return [
            ("actor", self.actor, self.target_actor),
            ("critic", self.critic, self.target_critic),
        ]

    # -- checkpoints ---------------------------------------------------------------------------

    def save(self, path: str, *, include_replay: bool = True) -> None:
        """Everything needed to resume exactly: see :mod:`fl_swarm_agent.checkpoint`."""
        save_agent(self, path, include_replay=include_replay)

    def load(self, path: str, *, restore_global_rng: bool = True) -> None:
        load_agent(self, path, restore_global_rng=restore_global_rng)

    def counters(self) -> dict[str, Any]:
        return {
            "steps": self.steps,
            "updates": self.updates,
            "episodes": self.episodes,
            "last_train_step": self._last_train_step,
            "last_target_step": self._last_target_step,
        }

    def set_counters(self, counters: Mapping[str, Any]) -> None:
        self.steps = int(counters["steps"])
        self.updates = int(counters["updates"])
        self.episodes = int(counters["episodes"])
        self._last_train_step = int(counters["last_train_step"])
        self._last_target_step = int(counters["last_target_step"])
