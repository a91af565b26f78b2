"""Typed settings of SASD and its add-ons: one default and one check per key (``conf/algo/sasd.yaml`` mirrors them).

Every value of the ``algo`` config group passes through :func:`sasd_settings`, so a misspelt key or a value
out of range stops the program with a :class:`~safe_skills.config_utils.ConfigError` that names it and what
is allowed. ``tests/test_settings.py`` checks that the YAML files hold exactly these defaults.
"""

from __future__ import annotations

import math

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from safe_skills.algorithms.lagrange import DUAL_ERRORS
from safe_skills.config_utils import from_mapping, require

ACTOR_TERMS = ("advantage", "q", "logit")
CONSTRAINT_ON = ("sampled", "mean")


@dataclass
class DiscriminatorSettings:
    """The skill discriminator q(z|s, s') and its encoder phi (Eqs. 5, 6, 8)."""

    objective: str = "lsd"
    """The skill-discovery objective, from ``models.discriminator.OBJECTIVES``: ``lsd`` (the paper's: phi 1-Lipschitz by
    spectral normalisation) or ``metra`` (METRA's dual constraint ||phi(s') - phi(s)|| <= 1)."""
    hidden_dims: list[int] = field(default_factory=lambda: [256, 256, 256, 256])
    """phi's hidden layers (paper IV-D: 4 x 256)."""
    input_scale: float | list[float] = field(default_factory=lambda: [10.0] * 3 + [1.0] * 9)
    """Multiplies phi's input (one value, or one per input: on AMBIDEX the box's x, y, z in m, then its rotation
    matrix): the metric in which LSD measures how far a skill travels. The default is AMBIDEX's (10 cm of box travel
    as 1; docs/results.md); 1 is the paper's, in which 10 cm of box position weighs as little as 0.07 rad of yaw,
    and what ``conf/env/pointmass.yaml`` sets for the point's two coordinates."""
    heading_scale: float = 0.0
    """> 0: phi also sees the box's heading in the table plane, (cos yaw, sin yaw) times this (AMBIDEX only), so that a
    turn on the table is worth discovering without weighing the whole rotation matrix, which rewards tipping the box
    over as much (docs/results.md, 2026-12-24). 0: off (the paper's input)."""
    learning_rate: float = 1e-4
    num_epochs: int = 2
    """Passes over each rollout per update."""
    num_mini_batches: int = 4

    def __post_init__(self) -> None:
        from safe_skills.models.discriminator import OBJECTIVES

        require(self.objective in OBJECTIVES, "algo.discriminator.objective", self.objective,
                f"one of {', '.join(OBJECTIVES)}")
        scale = self.input_scale if isinstance(self.input_scale, list) else [self.input_scale]
        require(len(scale) > 0 and all(math.isfinite(v) and v > 0 for v in scale), "algo.discriminator.input_scale",
                self.input_scale, "a number > 0 or a list of them, one per discovery input")
        require(math.isfinite(self.heading_scale) and self.heading_scale >= 0, "algo.discriminator.heading_scale",
                self.heading_scale, "a number >= 0 (0: off)")
        _check_optimisation("algo.discriminator", self.learning_rate, self.num_epochs, self.num_mini_batches)


@dataclass
class SafetyCriticSettings:
    """The safety critic Q_safe(s, a) (Eqs. 3, 4) and how the actor uses it (Eq. 10)."""

    hidden_dims: list[int] = field(default_factory=lambda: [512, 512, 512, 512])
    """Hidden layers (paper IV-D: 4 x 512, tanh output)."""
    gamma: float = 0.99
    """gamma_safe of Eq. 3."""
    lam: float = 0.95
    """TD(lambda) of the critic's target and of the cost advantage; 0 is Eq. 4's one-step target."""
    learning_rate: float = 3e-4
    num_epochs: int = 2
    num_mini_batches: int = 4
    target_tau: float = 0.02
    """Polyak rate of the delayed target network, per gradient step."""
    actor_term: str = "advantage"
    """The actor's safety term: ``advantage`` (the critic's cost advantage inside PPO's surrogate), ``q`` (Eq. 10 as
    written: lambda E[Q_safe(s, a~pi)]) or ``logit`` (its pre-tanh value). docs/sasd.md compares them."""
    cost_advantage_std_floor: float = 0.01
    """``advantage``: the cost advantage is divided by max(its standard deviation, this)."""

    def __post_init__(self) -> None:
        require(0.0 < self.gamma < 1.0, "algo.safety_critic.gamma", self.gamma, "a discount in (0, 1)")
        require(0.0 <= self.lam <= 1.0, "algo.safety_critic.lam", self.lam, "a value in [0, 1]")
        require(0.0 < self.target_tau <= 1.0, "algo.safety_critic.target_tau", self.target_tau, "a rate in (0, 1]")
        require(self.actor_term in ACTOR_TERMS, "algo.safety_critic.actor_term", self.actor_term,
                f"one of {', '.join(ACTOR_TERMS)}")
        require(self.cost_advantage_std_floor > 0.0, "algo.safety_critic.cost_advantage_std_floor",
                self.cost_advantage_std_floor, "a value > 0")
        _check_optimisation("algo.safety_critic", self.learning_rate, self.num_epochs, self.num_mini_batches)


@dataclass
class LagrangeSettings:
    """The multiplier lambda >= 0 of Eq. 10 (Algorithm 1, line 14)."""

    init: float = 1.0
    """lambda at the start: the untrained policy is safe, so the constraint binds from the first update."""
    lr: float = 0.5
    """Projected gradient step on (E[Q_safe] - epsilon), per iteration."""
    normalize: bool = True
    """Divide the actor's objective by 1 + lambda: lambda weighs safety against discovery, never scales both."""
    max_value: float = 100.0
    """Cap on lambda."""
    pid: bool = False
    """A PID Lagrangian (Stooke et al. 2020) with ``kp``, ``ki``, ``kd`` instead of the dual step."""
    constraint_on: str = "sampled"
    """What E[Q_safe] of the dual step is taken over: ``sampled`` (the rollout's own actions, the training policy)
    or ``mean`` (Q_safe(s, mean of pi(.|s, z)), the action the skills are deployed with)."""
    normalize_entropy: bool = True
    """With ``normalize``: divide PPO's entropy bonus by 1 + lambda too, so that a large lambda does not leave the
    bonus in charge of the policy's noise (and of the failures the noise causes)."""
    kp: float = 0.5
    ki: float = 0.05
    kd: float = 0.0
    error: str = "absolute"
    """The error the dual step (or PID) acts on: ``absolute``, E[Q_safe] - epsilon (Algorithm 1, line 14), or
    ``relative``, clip((E[Q_safe] - epsilon) / epsilon, -1, 1), which rises and falls at the same rate."""

    def __post_init__(self) -> None:
        require(self.init >= 0.0, "algo.lagrange.init", self.init, "a value >= 0")
        require(self.lr > 0.0, "algo.lagrange.lr", self.lr, "a value > 0")
        require(self.max_value > 0.0, "algo.lagrange.max_value", self.max_value, "a value > 0")
        require(self.constraint_on in CONSTRAINT_ON, "algo.lagrange.constraint_on", self.constraint_on,
                f"one of {', '.join(CONSTRAINT_ON)}")
        require(self.error in DUAL_ERRORS, "algo.lagrange.error", self.error, f"one of {', '.join(DUAL_ERRORS)}")
        for name in ("kp", "ki", "kd"):
            require(getattr(self, name) >= 0.0, f"algo.lagrange.{name}", getattr(self, name), "a gain >= 0")


@dataclass
class SASDSettings:
    """Algorithm 1: which add-ons PPO carries and their settings (SD, SASD and SafeRL are three of these)."""

    name: str = "sasd"
    epsilon: float = 0.05
    """Bound on the probability of failure, E[Q_safe] < epsilon (Eq. 9)."""
    skill_discovery: bool = True
    """The skill-discovery add-on: the discriminator and the intrinsic reward (false: PPO on the env's own reward)."""
    safety_enabled: bool = True
    """The safety add-on's multiplier and actor term (false: the critic is still trained and logged, lambda stays 0)."""
    action_bound_coef: float = 1.0
    """Gaussian policy only: coef * E[sum_i max(|mu_i| - 1, 0)^2] against the mean's drift beyond the env's clamp."""
    ppo: dict = field(default_factory=dict)
    """rsl-rl-lib's PPO arguments (checked by PPO itself)."""
    discriminator: DiscriminatorSettings = field(default_factory=DiscriminatorSettings)
    safety_critic: SafetyCriticSettings = field(default_factory=SafetyCriticSettings)
    lagrange: LagrangeSettings = field(default_factory=LagrangeSettings)

    def __post_init__(self) -> None:
        require(0.0 < self.epsilon < 1.0, "algo.epsilon", self.epsilon, "a probability in (0, 1)")
        require(self.action_bound_coef >= 0.0, "algo.action_bound_coef", self.action_bound_coef, "a value >= 0")
        require(self.skill_discovery or self.safety_enabled, "algo.skill_discovery", self.skill_discovery,
                "true when algo.safety_enabled is false (PPO with neither add-on is not SASD)")


def sasd_settings(algo: Mapping[str, Any], prefix: str = "algo", extra_keys: tuple[str, ...] = ()) -> SASDSettings:
    """The typed :class:`SASDSettings` of an ``algo`` mapping; keys in ``extra_keys`` (a command's own, such as
    the SafeRL baseline's ``reward_scale``) are left out; any other unknown key is an error naming the allowed ones."""
    values = {k: v for k, v in dict(algo).items() if k not in extra_keys}
    return from_mapping(SASDSettings, values, prefix)


def _check_optimisation(prefix: str, learning_rate: float, epochs: int, mini_batches: int) -> None:
    require(learning_rate > 0.0, f"{prefix}.learning_rate", learning_rate, "a value > 0")
    require(epochs >= 1, f"{prefix}.num_epochs", epochs, "an integer >= 1")
    require(mini_batches >= 1, f"{prefix}.num_mini_batches", mini_batches, "an integer >= 1")
