"""SASD (Algorithm 1): rsl-rl-lib's PPO with a skill discriminator, a safety critic and a Lagrangian term.

Per iteration, after the rollout (``update``):

  10  train the discriminator phi on the fresh transitions (Eq. 6)
  11  recompute every transition's reward r_t = (phi(s_{t+1}) - phi(s_t))^T z_t (Eq. 8), then GAE
  12  train the safety critic on I(s) + (1 - I(s)) gamma_safe Qbar(s', a') (Eq. 4)
  13  PPO on the intrinsic advantage plus lambda * E_{a~pi(.|s,z)}[Q_safe(s, a)] (Eq. 10)
  14  lambda <- max(0, lambda + lr (E[Q_safe] - epsilon))

Plugged into rsl-rl-lib's OnPolicyRunner with ``algorithm.class_name = "safe_skills.algorithms.sasd:SASD"``.
"""

from __future__ import annotations

import time
from typing import Any

import torch
from tensordict import TensorDict

from rsl_rl.algorithms import PPO
from rsl_rl.utils.utils import reduce_gradients_in_buckets
from safe_skills.algorithms.lagrange import LagrangeMultiplier
from safe_skills.models.discriminator import SkillDiscriminator
from safe_skills.models.safety_critic import SafetyCritic


class SafetyLagrangianTerm:
    """lambda * E[Q_safe(s, a~)] with a~ = mu + sigma * xi reparameterised from pi_theta(.|s, z) (Eq. 10).

    rsl-rl-lib's PPO adds one auxiliary loss inside its mini-batch loop, the one of its symmetry
    extension (``augment_batch``, ``compute_loss``, ``use_mirror_loss``, ``mirror_loss_coeff``). This class
    implements that interface, so the term is optimised jointly with the clipped surrogate, in the same
    mini-batches and optimiser steps, without re-implementing PPO.update.

    ``actor_term`` picks what the actor minimises: ``"q"`` is Eq. 10 as written, lambda * E[tanh(u(s, a~))];
    ``"logit"`` is lambda * E[u(s, a~)], the pre-tanh value. Both push every action the same way (tanh is
    increasing), but where the critic has learnt that nearly everything fails (Q_safe -> 1, as for a random
    torque policy) the gradient of "q" is scaled by 1 - Q^2 ~ 0 and the actor learns nothing from it.

    ``bound_coef`` adds bound_coef * E[sum_i max(|mu_i| - 1, 0)^2]: the env clamps actions to [-1, 1], so
    nothing else stops PPO's Gaussian mean from drifting beyond the bound, where the clamped action (and so
    Q_safe) no longer depends on it. It applies with the safety term off too (the SD baseline).
    """

    use_mirror_loss = True
    mirror_loss_coeff = 1.0
    ACTOR_TERMS = ("q", "logit")

    def __init__(
        self,
        safety_critic: SafetyCritic,
        multiplier: LagrangeMultiplier,
        active: bool,
        actor_term: str = "q",
        bound_coef: float = 0.0,
    ) -> None:
        if actor_term not in self.ACTOR_TERMS:
            raise ValueError(f"algo.safety_critic.actor_term must be one of {self.ACTOR_TERMS}, got {actor_term!r}")
        if not bound_coef >= 0.0:
            raise ValueError(f"algo.action_bound_coef must be >= 0, got {bound_coef!r}")
        self.safety_critic = safety_critic
        self.multiplier = multiplier
        self.active = active
        self.actor_term = actor_term
        self.bound_coef = float(bound_coef)
        self.bound_loss_sum: torch.Tensor | None = None  # summed over mini-batches, read once per update
        self.bound_loss_count = 0

    def augment_batch(self, batch: Any, original_batch_size: int) -> None:
        """No augmentation (part of the auxiliary-loss interface)."""

    def compute_loss(self, actor: torch.nn.Module, batch: Any, original_batch_size: int) -> torch.Tensor:
        """lambda * mean Q_safe(s, mu + sigma xi) (or its logit), plus the bound loss on mu.

        The safety term's gradient reaches the actor through mu and sigma (a reparameterised sample)."""
        mean, std = actor.output_mean[:original_batch_size], actor.output_std[:original_batch_size]
        loss = torch.zeros((), device=mean.device)
        if self.bound_coef > 0.0:
            bound = (mean.abs() - 1.0).clamp(min=0.0).pow(2).sum(dim=-1).mean()
            self.bound_loss_sum = bound.detach() if self.bound_loss_sum is None else self.bound_loss_sum + bound.detach()
            self.bound_loss_count += 1
            loss = loss + self.bound_coef * bound
        if self.active and self.multiplier.value > 0.0:
            action = mean + std * torch.randn_like(mean)
            state = batch.observations["state"][:original_batch_size]
            critic = self.safety_critic.logit if self.actor_term == "logit" else self.safety_critic
            loss = loss + self.multiplier.value * critic(state, action).mean()
        return loss

    def pop_bound_loss(self) -> float:
        """Mean bound loss over the mini-batches since the last call (0 when off)."""
        value = 0.0 if self.bound_loss_sum is None else self.bound_loss_sum.item() / self.bound_loss_count
        self.bound_loss_sum, self.bound_loss_count = None, 0
        return value


class SASD(PPO):
    """PPO on the skill-discovery reward, constrained by a safety critic through a Lagrange multiplier."""

    def __init__(
        self,
        actor,
        critic,
        storage,
        *,
        epsilon: float = 0.05,
        safety_enabled: bool = True,
        skill_discovery: bool = True,
        discriminator: dict | None = None,
        safety_critic: dict | None = None,
        lagrange: dict | None = None,
        action_bound_coef: float = 0.0,
        **ppo_kwargs: Any,
    ) -> None:
        if ppo_kwargs.get("symmetry_cfg"):
            raise ValueError("SASD uses PPO's auxiliary-loss slot for its Lagrangian term: symmetry_cfg must be None")
        super().__init__(actor, critic, storage, **ppo_kwargs)
        disc_cfg = dict(discriminator or {})
        sc_cfg = dict(safety_critic or {})
        obs = storage.observations
        box_dim = obs["box_pose"].shape[-1]
        skill_dim = obs["skill"].shape[-1]
        state_dim = obs["state"].shape[-1]
        action_dim = storage.actions.shape[-1]
        self.discriminator = SkillDiscriminator(
            box_dim,
            skill_dim,
            hidden_dims=disc_cfg.pop("hidden_dims", (256,) * 4),
            constraint=disc_cfg.pop("constraint", "spectral_norm"),
        ).to(self.device)
        self.disc_lr = disc_cfg.pop("learning_rate", 1e-4)
        self.disc_epochs = disc_cfg.pop("num_epochs", 2)
        self.disc_mini_batches = disc_cfg.pop("num_mini_batches", 4)
        self.disc_optimizer = torch.optim.Adam(self.discriminator.parameters(), lr=self.disc_lr)
        self.safety_critic = SafetyCritic(state_dim, action_dim, sc_cfg.pop("hidden_dims", (512,) * 4)).to(self.device)
        self.safety_gamma = sc_cfg.pop("gamma", 0.99)
        self.safety_epochs = sc_cfg.pop("num_epochs", 2)
        self.safety_mini_batches = sc_cfg.pop("num_mini_batches", 4)
        self.safety_tau = sc_cfg.pop("target_tau", 0.02)
        actor_term = sc_cfg.pop("actor_term", "q")
        self.safety_optimizer = torch.optim.Adam(self.safety_critic.net.parameters(), lr=sc_cfg.pop("learning_rate", 3e-4))
        for name, rest in (("discriminator", disc_cfg), ("safety_critic", sc_cfg)):
            if rest:
                raise ValueError(f"unknown key(s) algo.{name}.{', '.join(rest)}")
        self.multiplier = LagrangeMultiplier(epsilon, enabled=safety_enabled, **(lagrange or {}))
        self.safety_enabled = safety_enabled
        # false: no discriminator and no intrinsic reward; PPO optimises the env's own (task) reward, still under
        # the safety critic and multiplier. This is the SafeRL baseline of `safe-skills hrl algo=saferl`.
        self.skill_discovery = skill_discovery
        self.symmetry = SafetyLagrangianTerm(
            self.safety_critic, self.multiplier, safety_enabled, actor_term, bound_coef=action_bound_coef
        )

        T, N = storage.num_transitions_per_env, storage.num_envs
        dev = self.device
        self.next_box_pose = torch.zeros(T, N, box_dim, device=dev)
        self.next_state = torch.zeros(T, N, state_dim, device=dev)
        self.unsafe = torch.zeros(T, N, device=dev)  # I(s_t) of the stored state
        self.next_unsafe = torch.zeros(T, N, device=dev)  # I(s_{t+1}) before any reset
        self.time_outs = torch.zeros(T, N, device=dev)
        self._unsafe_now = torch.zeros(N, device=dev)
        self._last_obs: TensorDict | None = None
        self.iteration_stats: dict[str, float] = {}
        self.phase_seconds: dict[str, float] | None = None  # set to {} to time update()'s phases (syncs the device)

    # ------------------------------------------------------------------------------------------
    # rollout

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        """Record the transition (PPO) and what SASD needs besides: s_{t+1} before reset, I(s_t), I(s_{t+1})."""
        t = self.storage.step
        done = dones.to(self.device).float()
        self.next_box_pose[t] = extras["next_box_pose"]
        self.next_state[t] = extras["next_state"]
        self.next_unsafe[t] = extras["unsafe"]
        self.unsafe[t] = self._unsafe_now
        self.time_outs[t] = extras["time_outs"].float()
        self._unsafe_now = extras["unsafe"] * (1.0 - done)  # a reset state counts as safe
        # The env's reward is zero; PPO adds the time-out bootstrap gamma * V(s). The intrinsic reward is
        # added in update(), once the discriminator has been trained on this rollout.
        super().process_env_step(obs, rewards, dones, extras)

    def compute_returns(self, obs: TensorDict) -> None:
        """Deferred to :meth:`update` (rewards need the updated discriminator); keep the last observation."""
        self._last_obs = obs.clone()

    # ------------------------------------------------------------------------------------------
    # update: Algorithm 1, lines 10-14

    def update(self) -> dict[str, float]:
        """Discriminator, rewards and returns, safety critic, PPO with the Lagrangian term, lambda."""
        s = self.storage
        box, skill = s.observations["box_pose"], s.observations["skill"]
        self._phase(None)
        if self.skill_discovery:
            disc_loss = self._train_discriminator(box, self.next_box_pose, skill)  # line 10
            self._phase("discriminator")
        with torch.no_grad():
            if self.skill_discovery:
                intrinsic = self.discriminator.reward(box, self.next_box_pose, skill)  # line 11, Eq. 8
                s.rewards += intrinsic.unsqueeze(-1)
            else:
                task_reward = s.rewards.mean().item()
            PPO.compute_returns(self, self._last_obs)
        self._phase("rewards_and_returns")
        safety_loss = self._train_safety_critic()  # line 12
        self._phase("safety_critic")
        for p in self.safety_critic.parameters():
            p.requires_grad_(False)  # Q_safe is a fixed function of the action in the actor's loss
        with torch.no_grad():
            mean_q = self.safety_critic(s.observations["state"], s.actions).mean().item()
        loss_dict = super().update()  # line 13 (clears the storage)
        self._phase("ppo_with_lagrangian")
        for p in self.safety_critic.net.parameters():
            p.requires_grad_(True)
        loss_dict["safety_lagrangian"] = loss_dict.pop("symmetry")
        loss_dict["safety_critic"] = safety_loss
        mean_q = self._mean_over_ranks(mean_q)  # every rank takes the same dual step
        lam = self.multiplier.update(mean_q)  # line 14
        self.iteration_stats = {
            "SASD/lambda": lam,
            "SASD/mean_q_safe": mean_q,
            "SASD/epsilon": self.multiplier.epsilon,
            "SASD/unsafe_state_fraction": self.unsafe.mean().item(),
            "SASD/action_bound_loss": self.symmetry.pop_bound_loss(),
        }
        if self.skill_discovery:
            loss_dict["discriminator"] = disc_loss
            self.iteration_stats["SASD/discovery_reward"] = intrinsic.mean().item()
        else:
            self.iteration_stats["SASD/task_reward"] = task_reward
        return loss_dict

    def _train_discriminator(self, box: torch.Tensor, next_box: torch.Tensor, skill: torch.Tensor) -> float:
        data = (box.flatten(0, 1), next_box.flatten(0, 1), skill.flatten(0, 1))
        total, count = 0.0, 0
        for idx in self._mini_batches(data[0].shape[0], self.disc_mini_batches, self.disc_epochs):
            loss = self.discriminator.loss(*(d[idx] for d in data))
            self.disc_optimizer.zero_grad()
            loss.backward()
            self._average_gradients(self.discriminator.parameters())
            self.disc_optimizer.step()
            total, count = total + loss.item(), count + 1
        return total / max(count, 1)

    def _train_safety_critic(self) -> float:
        s = self.storage
        T = s.num_transitions_per_env
        state, actions = s.observations["state"], s.actions
        dones = s.dones.squeeze(-1).float()
        with torch.no_grad():
            # a' = the action taken next where the episode goes on; else a sample of pi(.|s', z_t)
            policy_in = TensorDict(
                {"policy": torch.cat([self.next_state, s.observations["skill"]], dim=-1)},
                batch_size=[T, s.num_envs],
            ).flatten(0, 1)
            sampled = self.actor(policy_in, stochastic_output=True).reshape(actions.shape)
            next_actions = sampled.clone()
            next_actions[:-1] = torch.where((dones[:-1] > 0).unsqueeze(-1), sampled[:-1], actions[1:])
            # bootstrap unless the episode ended by a fault (not a time-out): truncation at T bootstraps
            bootstrap = 1.0 - dones * (1.0 - self.time_outs)
        data = (state, actions, self.unsafe, self.next_state, next_actions, bootstrap)
        flat = [d.flatten(0, 1) for d in data]
        total, count = 0.0, 0
        for idx in self._mini_batches(flat[0].shape[0], self.safety_mini_batches, self.safety_epochs):
            st, act, unsafe, nst, nact, boot = (d[idx] for d in flat)
            target = SafetyCritic.bellman_target(
                unsafe, self.safety_critic.target_value(nst, nact), boot, self.safety_gamma
            )
            loss = (self.safety_critic(st, act) - target).pow(2).mean()  # Eq. 4
            self.safety_optimizer.zero_grad()
            loss.backward()
            self._average_gradients(self.safety_critic.net.parameters())
            self.safety_optimizer.step()
            self.safety_critic.update_target(self.safety_tau)
            total, count = total + loss.item(), count + 1
        return total / max(count, 1)

    def _phase(self, name: str | None) -> None:
        """Profiling: add the seconds since the last call to ``phase_seconds[name]`` (no-op unless enabled)."""
        if self.phase_seconds is None:
            return
        if str(self.device).startswith("cuda"):
            torch.cuda.synchronize(self.device)
        now = time.perf_counter()
        if name is not None:
            self.phase_seconds[name] = self.phase_seconds.get(name, 0.0) + now - self._phase_t0
        self._phase_t0 = now

    # ------------------------------------------------------------------------------------------
    # several processes (torchrun): rsl-rl-lib syncs actor, critic, normalisers and the learning rate;
    # these keep the discriminator, the safety critic and lambda identical on every rank.

    def broadcast_parameters(self) -> None:
        """Rank 0's actor, critic, discriminator, safety critic (and target) and lambda to every rank."""
        super().broadcast_parameters()
        for model in (self.discriminator, self.safety_critic):
            for tensor in model.state_dict().values():
                torch.distributed.broadcast(tensor, src=0)
        value = torch.tensor([self.multiplier.value], dtype=torch.float64, device=self.device)
        torch.distributed.broadcast(value, src=0)
        self.multiplier.value = float(value.item())

    def _average_gradients(self, params) -> None:
        if self.is_multi_gpu:
            reduce_gradients_in_buckets(params, self.gpu_world_size, self.grad_reduce_bucket_mb)

    def _mean_over_ranks(self, value: float) -> float:
        if not self.is_multi_gpu:
            return value
        t = torch.tensor([value], dtype=torch.float64, device=self.device)
        torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.SUM)
        return float(t.item()) / self.gpu_world_size

    def _mini_batches(self, n: int, num_mini_batches: int, epochs: int):
        size = max(1, n // num_mini_batches)
        for _ in range(epochs):
            perm = torch.randperm(n, device=self.device)
            for i in range(num_mini_batches):
                yield perm[i * size : (i + 1) * size]

    # ------------------------------------------------------------------------------------------
    # checkpoints

    def save(self) -> dict:
        """PPO's models and optimiser, plus discriminator, safety critic (and target), optimisers, lambda."""
        saved = super().save()
        saved["discriminator_state_dict"] = self.discriminator.state_dict()
        saved["discriminator_optimizer_state_dict"] = self.disc_optimizer.state_dict()
        saved["safety_critic_state_dict"] = self.safety_critic.state_dict()
        saved["safety_optimizer_state_dict"] = self.safety_optimizer.state_dict()
        saved["lagrange"] = self.multiplier.state_dict()
        saved["learning_rate"] = self.learning_rate
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """Restore :meth:`save` (everything, so training resumes where it stopped)."""
        load_iteration = super().load(loaded_dict, load_cfg, strict)
        self.discriminator.load_state_dict(loaded_dict["discriminator_state_dict"], strict=strict)
        self.disc_optimizer.load_state_dict(loaded_dict["discriminator_optimizer_state_dict"])
        self.safety_critic.load_state_dict(loaded_dict["safety_critic_state_dict"], strict=strict)
        self.safety_optimizer.load_state_dict(loaded_dict["safety_optimizer_state_dict"])
        self.multiplier.load_state_dict(loaded_dict["lagrange"])
        self.learning_rate = float(loaded_dict.get("learning_rate", self.learning_rate))
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate
        return load_iteration
