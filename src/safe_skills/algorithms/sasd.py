"""SASD (Algorithm 1): rsl-rl-lib's PPO carrying two add-ons, skill discovery and safety.

Per iteration, after the rollout (``update``), the lines of Algorithm 1:

  10  the skill-discovery add-on trains its discriminator on the fresh transitions (Eq. 6)
  11  it recomputes every transition's reward r_t = (phi(s_{t+1}) - phi(s_t))^T z_t (Eq. 8), then PPO's GAE
  12  the safety add-on trains its critic on the discounted probability of failure (Eqs. 3, 4)
  14  lambda <- max(0, lambda + lr (E[Q_safe] - epsilon)), taken before the policy step so that the policy
      step uses the multiplier of the current policy's estimate
  13  PPO on the intrinsic objective with the safety term of Eq. 10, divided by 1 + lambda

Which add-ons are on makes the method: SASD both; SD (``algo.safety_enabled=false``) discovery, with the critic
only monitored; SafeRL (``algo.skill_discovery=false``) safety on the env's own task reward.

Plugged into rsl-rl-lib's OnPolicyRunner with ``algorithm.class_name = "safe_skills.algorithms.sasd:SASD"``;
its settings are :class:`~safe_skills.algorithms.settings.SASDSettings`.
"""

from __future__ import annotations

import time
from typing import Any

import torch
from tensordict import TensorDict

from rsl_rl.algorithms import PPO
from safe_skills.algorithms.distributed import Ranks
from safe_skills.algorithms.safety import SafetyAddOn
from safe_skills.algorithms.settings import SASDSettings, sasd_settings
from safe_skills.algorithms.skill_discovery import SkillDiscovery
from safe_skills.algorithms.transitions import TransitionExtras


class SASD(PPO):
    """PPO on the skill-discovery reward, constrained by a safety critic through a Lagrange multiplier."""

    def __init__(self, actor, critic, storage, *, device: str = "cpu", multi_gpu_cfg: dict | None = None,
                 symmetry_cfg: dict | None = None, rnd_cfg: dict | None = None, **algo: Any) -> None:
        """``algo``: the ``algo`` config group (:class:`SASDSettings`, PPO's own arguments under ``ppo``)."""
        if symmetry_cfg or rnd_cfg:
            raise ValueError("SASD uses PPO's auxiliary-loss slot for its safety term: symmetry_cfg and rnd_cfg must "
                             "be None")
        self.settings: SASDSettings = sasd_settings(algo)
        super().__init__(actor, critic, storage, device=device, multi_gpu_cfg=multi_gpu_cfg, **self.settings.ppo)
        obs = storage.observations
        skill_dim, state_dim = obs["skill"].shape[-1], obs["state"].shape[-1]
        discovery_dim = obs["discovery"].shape[-1] if self.settings.skill_discovery else None
        self.ranks = Ranks(self.gpu_world_size, self.grad_reduce_bucket_mb, self.device)
        self.discovery = (SkillDiscovery(self.settings.discriminator, discovery_dim, skill_dim, self.device, self.ranks)
                          if self.settings.skill_discovery else None)
        self.base_entropy_coef = self.entropy_coef
        self.safety = SafetyAddOn(self.settings, state_dim, storage.actions.shape[-1], self.device, self.ranks)
        self.symmetry = self.safety.actor_term  # rsl-rl-lib's auxiliary-loss slot, inside PPO's mini-batch loop
        self.extras = TransitionExtras(storage.num_transitions_per_env, storage.num_envs, state_dim, discovery_dim,
                                       self.device)
        self._last_obs: TensorDict | None = None
        self.iteration_stats: dict[str, float] = {}
        self.phase_seconds: dict[str, float] | None = None  # set to {} to time update()'s phases (syncs the device)

    # ------------------------------------------------------------------------------------------
    # rollout (Algorithm 1, line 8)

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        """Record the transition (PPO) and what the add-ons need besides: s_{t+1} before reset, I(s_t), I(s_{t+1})."""
        self.extras.record(self.storage.step, dones, extras)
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
        s, x = self.storage, self.extras
        losses: dict[str, float] = {}
        self._phase(None)
        if self.discovery is not None:
            losses["discriminator"] = self.discovery.update(s.observations["discovery"], x.next_discovery,
                                                            s.observations["skill"])  # line 10
            self._phase("discriminator")
        with torch.no_grad():
            if self.discovery is not None:
                intrinsic = self.discovery.intrinsic_reward(s.observations["discovery"], x.next_discovery,
                                                            s.observations["skill"])  # line 11
                s.rewards += intrinsic.unsqueeze(-1)
            else:
                task_reward = s.rewards.mean().item()
            PPO.compute_returns(self, self._last_obs)  # GAE; standardised reward advantages in s.advantages
        self._phase("rewards_and_returns")
        losses["safety_critic"] = self.safety.update_critic(s, x, self.actor)  # line 12
        self._phase("safety_critic")
        mean_q = self.safety.mean_q(s, self.actor)
        lam = self.safety.dual_step(mean_q)  # line 14
        cost_stats = self.safety.apply_actor_term(s, x, self.actor, lam)  # Eq. 10
        lag = self.settings.lagrange
        if lag.normalize and lag.normalize_entropy:  # the bonus is part of the actor's objective divided by 1 + lambda
            self.entropy_coef = self.base_entropy_coef / (1.0 + lam)
        with self.safety.frozen():
            ppo_losses = super().update()  # line 13 (clears the storage)
        self._phase("ppo_with_safety_term")
        ppo_losses["safety_actor_term"] = ppo_losses.pop("symmetry")
        self.iteration_stats = {
            "SASD/lambda": lam,
            "SASD/mean_q_safe": mean_q,
            "SASD/epsilon": self.settings.epsilon,
            "SASD/unsafe_state_fraction": x.unsafe.mean().item(),
            "SASD/action_bound_loss": self.safety.actor_term.pop_bound_loss(),
            **cost_stats,
        }
        if self.discovery is not None:
            self.iteration_stats["SASD/discovery_reward"] = intrinsic.mean().item()
        else:
            self.iteration_stats["SASD/task_reward"] = task_reward
        return {**ppo_losses, **losses}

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
    # the add-ons keep the discriminator, the safety critic and lambda identical on every rank.

    def broadcast_parameters(self) -> None:
        """Rank 0's actor, critic, discriminator, safety critic (and target) and lambda to every rank."""
        super().broadcast_parameters()
        if self.discovery is not None:
            self.discovery.broadcast()
        self.safety.broadcast()

    # ------------------------------------------------------------------------------------------
    # checkpoints

    def save(self) -> dict:
        """PPO's models and optimiser, the add-ons' modules and optimisers, lambda, the learning rate."""
        saved = super().save()
        if self.discovery is not None:
            saved.update(self.discovery.state_dict())
        saved.update(self.safety.state_dict())
        saved["learning_rate"] = self.learning_rate
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """Restore :meth:`save` (everything, so training resumes where it stopped)."""
        load_iteration = super().load(loaded_dict, load_cfg, strict)
        if self.discovery is not None:
            self.discovery.load_state_dict(loaded_dict, strict=strict)
        self.safety.load_state_dict(loaded_dict, strict=strict)
        self.learning_rate = float(loaded_dict.get("learning_rate", self.learning_rate))
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate
        return load_iteration

