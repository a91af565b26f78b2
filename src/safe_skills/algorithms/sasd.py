"""SASD (Algorithm 1): rsl-rl-lib's PPO with a skill discriminator, a safety critic and a Lagrange multiplier.

Per iteration, after the rollout (``update``):

  10  train the discriminator phi on the fresh transitions (Eq. 6)
  11  recompute every transition's reward r_t = (phi(s_{t+1}) - phi(s_t))^T z_t (Eq. 8), then GAE
  12  train the safety critic on the discounted probability of failure (Eq. 4, or its TD(lambda) form)
  14  lambda <- max(0, lambda + lr (E[Q_safe] - epsilon)), taken before the policy step so that the policy
      step uses the multiplier of the current policy's estimate
  13  PPO on the intrinsic objective minus lambda times the safety term (Eq. 10), divided by 1 + lambda

The safety term of the actor (``safety_critic.actor_term``) is either the cost advantage of the safety
critic inside PPO's surrogate (``advantage``, PPO-Lagrangian) or Eq. 10's reparameterised
lambda * E[Q_safe(s, a~)] (``q``, or ``logit`` on the pre-tanh value). docs/sasd.md compares them.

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
from safe_skills.algorithms.safety_actor_term import CRITIC_ACTOR_TERMS, SafetyActorTerm
from safe_skills.algorithms.safety_returns import cost_advantages, safety_lambda_returns
from safe_skills.config_utils import ConfigError
from safe_skills.models.discriminator import SkillDiscriminator
from safe_skills.models.safety_critic import SafetyCritic

ACTOR_TERMS = ("advantage", *CRITIC_ACTOR_TERMS)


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
        action_bound_coef: float = 1.0,
        **ppo_kwargs: Any,
    ) -> None:
        if ppo_kwargs.get("symmetry_cfg"):
            raise ValueError("SASD uses PPO's auxiliary-loss slot for its safety term: symmetry_cfg must be None")
        super().__init__(actor, critic, storage, **ppo_kwargs)
        disc_cfg = dict(discriminator or {})
        sc_cfg = dict(safety_critic or {})
        lag_cfg = dict(lagrange or {})
        obs = storage.observations
        skill_dim = obs["skill"].shape[-1]
        state_dim = obs["state"].shape[-1]
        action_dim = storage.actions.shape[-1]
        # false: no discriminator and no intrinsic reward; PPO optimises the env's own (task) reward, still under
        # the safety critic and multiplier. This is the SafeRL baseline of `safe-skills hrl algo=saferl`.
        self.skill_discovery = skill_discovery
        discovery_dim = obs["discovery"].shape[-1] if skill_discovery else 1
        self.discriminator = SkillDiscriminator(
            discovery_dim,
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
        self.safety_lam = sc_cfg.pop("lam", 0.95)
        self.safety_epochs = sc_cfg.pop("num_epochs", 2)
        self.safety_mini_batches = sc_cfg.pop("num_mini_batches", 4)
        self.safety_tau = sc_cfg.pop("target_tau", 0.02)
        self.actor_term = sc_cfg.pop("actor_term", "advantage")
        self.cost_advantage_std_floor = sc_cfg.pop("cost_advantage_std_floor", 0.01)
        self.safety_optimizer = torch.optim.Adam(self.safety_critic.net.parameters(), lr=sc_cfg.pop("learning_rate", 3e-4))
        self.normalize_objective = bool(lag_cfg.pop("normalize", True))
        for name, rest in (("discriminator", disc_cfg), ("safety_critic", sc_cfg)):
            if rest:
                raise ConfigError(f"unknown key(s) algo.{name}.{', '.join(rest)}")
        if self.actor_term not in ACTOR_TERMS:
            raise ConfigError(f"algo.safety_critic.actor_term={self.actor_term!r} is not allowed: expected one of "
                              f"{', '.join(ACTOR_TERMS)}")
        if not 0.0 <= self.safety_lam <= 1.0:
            raise ConfigError(f"algo.safety_critic.lam={self.safety_lam!r} is not allowed: expected a value in [0, 1]")
        if not self.cost_advantage_std_floor > 0.0:
            raise ConfigError(f"algo.safety_critic.cost_advantage_std_floor={self.cost_advantage_std_floor!r} is not "
                              "allowed: expected a value > 0")
        self.multiplier = LagrangeMultiplier(epsilon, enabled=safety_enabled, **lag_cfg)
        self.safety_enabled = safety_enabled
        self.symmetry = SafetyActorTerm(self.safety_critic, safety_enabled and self.actor_term in CRITIC_ACTOR_TERMS,
                                        self.actor_term, bound_coef=action_bound_coef)

        T, N = storage.num_transitions_per_env, storage.num_envs
        dev = self.device
        self.next_discovery = torch.zeros(T, N, discovery_dim, device=dev)
        self.next_state = torch.zeros(T, N, state_dim, device=dev)
        self.unsafe = torch.zeros(T, N, device=dev)  # I(s_t) of the stored state
        self.next_unsafe = torch.zeros(T, N, device=dev)  # I(s_{t+1}) before any reset; a fault counts as unsafe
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
        time_out = extras["time_outs"].to(self.device).float()
        if self.skill_discovery:
            self.next_discovery[t] = extras["next_discovery"]
        self.next_state[t] = extras["next_state"]
        self.next_unsafe[t] = torch.maximum(extras["unsafe"], done * (1.0 - time_out))  # a fault is a failure
        self.unsafe[t] = self._unsafe_now
        self.time_outs[t] = time_out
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
        """Discriminator, rewards and returns, safety critic, lambda, PPO with the safety term."""
        s = self.storage
        self._phase(None)
        if self.skill_discovery:
            disc_loss = self._train_discriminator(s.observations["discovery"], self.next_discovery,
                                                  s.observations["skill"])  # line 10
            self._phase("discriminator")
        with torch.no_grad():
            if self.skill_discovery:
                intrinsic = self.discriminator.reward(s.observations["discovery"], self.next_discovery,
                                                      s.observations["skill"])  # line 11, Eq. 8
                s.rewards += intrinsic.unsqueeze(-1)
            else:
                task_reward = s.rewards.mean().item()
            PPO.compute_returns(self, self._last_obs)  # GAE; standardised reward advantages in s.advantages
        self._phase("rewards_and_returns")
        safety_loss = self._train_safety_critic()  # line 12
        self._phase("safety_critic")
        with torch.no_grad():
            mean_q = self.safety_critic(s.observations["state"], s.actions).mean().item()
        mean_q = self._mean_over_ranks(mean_q)  # every rank takes the same dual step
        lam = self.multiplier.update(mean_q)  # line 14
        cost_stats = self._apply_safety_term(lam)
        for p in self.safety_critic.parameters():
            p.requires_grad_(False)  # Q_safe is a fixed function of the action in the actor's loss
        loss_dict = super().update()  # line 13 (clears the storage)
        self._phase("ppo_with_safety_term")
        for p in self.safety_critic.net.parameters():
            p.requires_grad_(True)
        loss_dict["safety_actor_term"] = loss_dict.pop("symmetry")
        loss_dict["safety_critic"] = safety_loss
        self.iteration_stats = {
            "SASD/lambda": lam,
            "SASD/mean_q_safe": mean_q,
            "SASD/epsilon": self.multiplier.epsilon,
            "SASD/unsafe_state_fraction": self.unsafe.mean().item(),
            "SASD/action_bound_loss": self.symmetry.pop_bound_loss(),
            **cost_stats,
        }
        if self.skill_discovery:
            loss_dict["discriminator"] = disc_loss
            self.iteration_stats["SASD/discovery_reward"] = intrinsic.mean().item()
        else:
            self.iteration_stats["SASD/task_reward"] = task_reward
        return loss_dict

    def _apply_safety_term(self, lam: float) -> dict[str, float]:
        """Put the safety term of Eq. 10 into the actor's objective with weight lambda (over 1 + lambda).

        ``advantage``: s.advantages <- (A_r - lambda A_c / sigma_c) / (1 + lambda), A_c the cost advantage
        (:mod:`safety_returns`), sigma_c its standard deviation (at least ``cost_advantage_std_floor``).
        ``q``/``logit``: the surrogate's advantages are divided by 1 + lambda and the critic term weighs
        lambda / (1 + lambda). Without ``lagrange.normalize`` the division by 1 + lambda is left out.
        """
        s = self.storage
        scale = 1.0 / (1.0 + lam) if self.normalize_objective else 1.0
        self.symmetry.weight = lam * scale
        if not self.safety_enabled or self.actor_term in CRITIC_ACTOR_TERMS:
            s.advantages *= scale
            return {}
        with torch.no_grad():
            adv_c = self._cost_advantages()
            std = float(self._mean_over_ranks(adv_c.std().item()))
            adv_c = (adv_c - adv_c.mean()) / max(std, self.cost_advantage_std_floor)
            s.advantages = (s.advantages - lam * adv_c.unsqueeze(-1)) * scale
        return {"SASD/cost_advantage_std": std}

    def _cost_advantages(self) -> torch.Tensor:
        """A_c(s_t, a_t) = G_t - V_c(s_t) with V_c(s) = Q_safe(s, mean action of pi(.|s, z)), shape (T, N)."""
        s = self.storage
        skill = s.observations["skill"]
        values = self.safety_critic(s.observations["state"], self.actor(s.observations)).clamp(min=0.0)
        next_obs = TensorDict({"policy": torch.cat([self.next_state, skill], dim=-1)}, batch_size=skill.shape[:2])
        next_values = self.safety_critic(self.next_state, self.actor(next_obs)).clamp(min=0.0)
        returns = safety_lambda_returns(self.unsafe, self.next_unsafe, s.dones.squeeze(-1).float(), next_values,
                                        self.safety_gamma, self.safety_lam)
        return cost_advantages(returns, values, self.unsafe)

    def _train_discriminator(self, box: torch.Tensor, next_box: torch.Tensor, skill: torch.Tensor) -> float:
        data = (box.flatten(0, 1), next_box.flatten(0, 1), skill.flatten(0, 1))
        total, count = 0.0, 0
        for idx in self._mini_batches(data[0].shape[0], self.disc_mini_batches, self.disc_epochs):
            loss = self.discriminator.loss(*(d[idx] for d in data))  # Eq. 6
            self.disc_optimizer.zero_grad()
            loss.backward()
            self._average_gradients(self.discriminator.parameters())
            self.disc_optimizer.step()
            total, count = total + loss.item(), count + 1
        return total / max(count, 1)

    def _train_safety_critic(self) -> float:
        """Fit Q_safe(s_t, a_t) to the TD(lambda) return of Eq. 3 built on the delayed target network (Eq. 4 at
        ``safety_critic.lam = 0``); the target is computed once per update, before the gradient steps."""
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
            next_values = self.safety_critic.target_value(self.next_state, next_actions)
            targets = safety_lambda_returns(self.unsafe, self.next_unsafe, dones, next_values, self.safety_gamma,
                                            self.safety_lam)
        flat = [d.flatten(0, 1) for d in (state, actions, targets)]
        total, count = 0.0, 0
        for idx in self._mini_batches(flat[0].shape[0], self.safety_mini_batches, self.safety_epochs):
            st, act, target = (d[idx] for d in flat)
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
