"""The safety add-on of PPO: the safety critic (and its target), the Lagrange multiplier and the actor's term.

PPO (:class:`~safe_skills.algorithms.sasd.SASD`) holds it and calls, once per rollout, :meth:`SafetyAddOn.update_critic`
(Algorithm 1, line 12), :meth:`SafetyAddOn.dual_step` (line 14) and :meth:`SafetyAddOn.apply_actor_term` (Eq. 10 in
line 13). With ``algo.safety_enabled=false`` (the SD baseline) the critic is still trained and logged and lambda
stays 0.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch
from tensordict import TensorDict

from safe_skills.algorithms.distributed import Ranks, mini_batches
from safe_skills.algorithms.lagrange import LagrangeMultiplier
from safe_skills.algorithms.safety_actor_term import CRITIC_ACTOR_TERMS, SafetyActorTerm
from safe_skills.algorithms.safety_returns import cost_advantages, safety_lambda_returns
from safe_skills.algorithms.settings import SASDSettings
from safe_skills.algorithms.transitions import TransitionExtras
from safe_skills.models.safety_critic import SafetyCritic


class SafetyAddOn:
    """Q_safe(s, a) trained on the rollouts, lambda on E[Q_safe] - epsilon, and the safety term of the actor."""

    def __init__(self, settings: SASDSettings, state_dim: int, action_dim: int, device: str | torch.device,
                 ranks: Ranks) -> None:
        sc, lag = settings.safety_critic, settings.lagrange
        self.settings = sc
        self.device = device
        self.ranks = ranks
        self.enabled = settings.safety_enabled
        self.normalize = lag.normalize
        self.constraint_on = lag.constraint_on
        self.critic = SafetyCritic(state_dim, action_dim, sc.hidden_dims).to(device)
        self.optimizer = torch.optim.Adam(self.critic.net.parameters(), lr=sc.learning_rate)
        self.multiplier = LagrangeMultiplier(settings.epsilon, init=lag.init, lr=lag.lr, enabled=self.enabled,
                                             pid=lag.pid, kp=lag.kp, ki=lag.ki, kd=lag.kd, max_value=lag.max_value,
                                             error=lag.error)
        # PPO's auxiliary-loss slot: Eq. 10's critic term (actor_term q/logit) and a Gaussian's bound loss
        self.actor_term = SafetyActorTerm(self.critic, self.enabled and sc.actor_term in CRITIC_ACTOR_TERMS,
                                          sc.actor_term, bound_coef=settings.action_bound_coef)

    # ------------------------------------------------------------------------------------------
    def update_critic(self, storage, extras: TransitionExtras, actor: torch.nn.Module) -> float:
        """Algorithm 1, line 12: fit Q_safe(s_t, a_t) to the TD(lambda) return of Eq. 3 built on the delayed target
        network (Eq. 4 at ``safety_critic.lam = 0``); the target is computed once, before the gradient steps."""
        s, sc = storage, self.settings
        state, actions = s.observations["state"], s.actions
        dones = s.dones.squeeze(-1).float()
        with torch.no_grad():
            # a' = the action taken next where the episode goes on; else a sample of pi(.|s', z_t)
            policy_in = TensorDict(
                {"policy": torch.cat([extras.next_state, s.observations["skill"]], dim=-1)},
                batch_size=[s.num_transitions_per_env, s.num_envs],
            ).flatten(0, 1)
            sampled = actor(policy_in, stochastic_output=True).reshape(actions.shape)
            next_actions = sampled.clone()
            next_actions[:-1] = torch.where((dones[:-1] > 0).unsqueeze(-1), sampled[:-1], actions[1:])
            next_values = self.critic.target_value(extras.next_state, next_actions)
            targets = safety_lambda_returns(extras.unsafe, extras.next_unsafe, dones, next_values, sc.gamma, sc.lam)
        flat = [d.flatten(0, 1) for d in (state, actions, targets)]
        total, count = torch.zeros((), device=self.device), 0  # summed on the device: one host sync per update
        for idx in mini_batches(flat[0].shape[0], sc.num_mini_batches, sc.num_epochs, self.device):
            st, act, target = (d[idx] for d in flat)
            loss = (self.critic(st, act) - target).pow(2).mean()  # Eq. 4
            self.optimizer.zero_grad()
            loss.backward()
            self.ranks.average_gradients(self.critic.net.parameters())
            self.optimizer.step()
            self.critic.update_target(sc.target_tau)
            total, count = total + loss.detach(), count + 1
        return total.item() / max(count, 1)

    @torch.no_grad()
    def mean_q(self, storage, actor: torch.nn.Module) -> float:
        """E[Q_safe(s, a)] over the rollout's states, averaged over ranks: with its own actions (the current
        policy's samples, ``lagrange.constraint_on=sampled``) or the policy's mean actions (``mean``)."""
        state = storage.observations["state"]
        actions = storage.actions if self.constraint_on == "sampled" else actor(storage.observations)
        return self.ranks.mean(self.critic(state, actions).mean().item())

    def dual_step(self, mean_q: float) -> float:
        """Algorithm 1, line 14: lambda <- max(0, lambda + lr (E[Q_safe] - epsilon)) (or the PID Lagrangian)."""
        return self.multiplier.update(mean_q)

    def apply_actor_term(self, storage, extras: TransitionExtras, actor: torch.nn.Module, lam: float) -> dict:
        """Put Eq. 10's safety term into the actor's objective with weight lambda (over 1 + lambda).

        ``advantage``: s.advantages <- (A_r - lambda A_c / sigma_c) / (1 + lambda), A_c the cost advantage
        (:mod:`safety_returns`), sigma_c its standard deviation (at least ``cost_advantage_std_floor``).
        ``q``/``logit``: the surrogate's advantages are divided by 1 + lambda and the critic term weighs
        lambda / (1 + lambda). Without ``lagrange.normalize`` the division by 1 + lambda is left out.
        """
        scale = 1.0 / (1.0 + lam) if self.normalize else 1.0
        self.actor_term.weight = lam * scale
        if not self.enabled or self.settings.actor_term in CRITIC_ACTOR_TERMS:
            storage.advantages *= scale
            return {}
        with torch.no_grad():
            adv_c = self.cost_advantages(storage, extras, actor)
            std = self.ranks.mean(adv_c.std().item())
            adv_c = (adv_c - adv_c.mean()) / max(std, self.settings.cost_advantage_std_floor)
            storage.advantages = (storage.advantages - lam * adv_c.unsqueeze(-1)) * scale
        return {"SASD/cost_advantage_std": std}

    def cost_advantages(self, storage, extras: TransitionExtras, actor: torch.nn.Module) -> torch.Tensor:
        """A_c(s_t, a_t) = G_t - V_c(s_t) with V_c(s) = Q_safe(s, mean action of pi(.|s, z)), shape (T, N)."""
        s, sc = storage, self.settings
        skill = s.observations["skill"]
        values = self.critic(s.observations["state"], actor(s.observations)).clamp(min=0.0)
        next_obs = TensorDict({"policy": torch.cat([extras.next_state, skill], dim=-1)}, batch_size=skill.shape[:2])
        next_values = self.critic(extras.next_state, actor(next_obs)).clamp(min=0.0)
        returns = safety_lambda_returns(extras.unsafe, extras.next_unsafe, s.dones.squeeze(-1).float(), next_values,
                                        sc.gamma, sc.lam)
        return cost_advantages(returns, values, extras.unsafe)

    @contextmanager
    def frozen(self):
        """Q_safe as a fixed function of the action while PPO steps the actor (Eq. 10's critic term)."""
        for p in self.critic.parameters():
            p.requires_grad_(False)
        try:
            yield
        finally:
            for p in self.critic.net.parameters():
                p.requires_grad_(True)

    # ------------------------------------------------------------------------------------------
    def broadcast(self) -> None:
        """Rank 0's critic (and target) and lambda to every rank."""
        self.ranks.broadcast_module(self.critic)
        self.multiplier.value = self.ranks.broadcast_value(self.multiplier.value)

    def state_dict(self) -> dict:
        """The critic (and target), its optimiser and the multiplier."""
        return {"safety_critic_state_dict": self.critic.state_dict(),
                "safety_optimizer_state_dict": self.optimizer.state_dict(),
                "lagrange": self.multiplier.state_dict()}

    def load_state_dict(self, state: dict, strict: bool = True) -> None:
        """Restore :meth:`state_dict`."""
        self.critic.load_state_dict(state["safety_critic_state_dict"], strict=strict)
        self.optimizer.load_state_dict(state["safety_optimizer_state_dict"])
        self.multiplier.load_state_dict(state["lagrange"])
