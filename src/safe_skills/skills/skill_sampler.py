"""The skill composition scheme p(tau_z; n, T): hold a skill for n steps, then draw a new one."""

from __future__ import annotations

import torch

from safe_skills.config_utils import ConfigError


def sample_unit_sphere(num: int, dim: int, device: torch.device | str, generator: torch.Generator | None = None):
    """z = z~ / ||z~|| with z~ ~ N(0, I): uniform on the unit hypersphere (Eq. 11)."""
    z = torch.randn(num, dim, device=device, generator=generator)
    return z / z.norm(dim=-1, keepdim=True).clamp_min(1e-12)


class SkillSampler:
    """Per-world skills z_t for the sequence (z_0, ..., z_{T-1}) ~ p(tau_z; n, T).

    Each world holds its skill for ``steps_per_skill`` (n) control steps, then draws a fresh one from
    the prior; an episode reset also draws a fresh skill and restarts the count. With ``min_steps_per_skill``
    (``skill.min_steps_per_skill``) each skill is held a number of steps drawn uniformly from
    [min_steps_per_skill, n] instead, so the skills also meet the faster switching a high-level policy may use.
    All state lives on the device; :meth:`step` performs no host synchronisation.
    """

    def __init__(
        self, num_envs: int, skill_dim: int, steps_per_skill: int, horizon: int, device: str, seed: int = 0,
        min_steps_per_skill: int | None = None,
    ) -> None:
        if not isinstance(skill_dim, int) or skill_dim < 1:
            raise ConfigError(f"skill.dim={skill_dim!r} is not allowed: expected an integer >= 1")
        if not isinstance(steps_per_skill, int) or not 1 <= steps_per_skill <= horizon:
            raise ConfigError(
                f"skill.steps_per_skill={steps_per_skill!r} is not allowed: expected an integer n with "
                f"1 <= n <= T = env.episode_length ({horizon})"
            )
        if min_steps_per_skill is not None and (
                not isinstance(min_steps_per_skill, int) or isinstance(min_steps_per_skill, bool)
                or not 1 <= min_steps_per_skill <= steps_per_skill):
            raise ConfigError(
                f"skill.min_steps_per_skill={min_steps_per_skill!r} is not allowed: expected null (every skill held "
                f"n steps) or an integer in [1, n = skill.steps_per_skill = {steps_per_skill}]"
            )
        self.num_envs = num_envs
        self.skill_dim = skill_dim
        self.steps_per_skill = steps_per_skill
        self.min_steps_per_skill = steps_per_skill if min_steps_per_skill is None else min_steps_per_skill
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed) + 7777)
        self.skills = sample_unit_sphere(num_envs, skill_dim, self.device, self.generator)
        self.steps_held = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self.hold_for = self._draw_holds()  # per world, the steps its present skill is held

    def step(self, dones: torch.Tensor) -> torch.Tensor:
        """Advance one control step; redraw z where n steps have passed or the episode ended.

        Returns the bool mask of worlds whose skill changed.
        """
        self.steps_held += 1
        switch = (self.steps_held >= self.hold_for) | dones.to(torch.bool)
        fresh = sample_unit_sphere(self.num_envs, self.skill_dim, self.device, self.generator)
        self.skills.copy_(torch.where(switch.unsqueeze(-1), fresh, self.skills))
        self.steps_held.masked_fill_(switch, 0)
        self._redraw_holds(switch)
        return switch

    def _redraw_holds(self, mask: torch.Tensor) -> None:
        """New hold lengths for the worlds in ``mask`` (nothing to draw, and no random number used, when min = n)."""
        if self.min_steps_per_skill < self.steps_per_skill:
            self.hold_for.copy_(torch.where(mask, self._draw_holds(), self.hold_for))

    def _draw_holds(self) -> torch.Tensor:
        """Per world, a hold length uniform in [min_steps_per_skill, steps_per_skill] (n when they are equal)."""
        if self.min_steps_per_skill == self.steps_per_skill:
            return torch.full((self.num_envs,), self.steps_per_skill, dtype=torch.long, device=self.device)
        return torch.randint(self.min_steps_per_skill, self.steps_per_skill + 1, (self.num_envs,),
                             generator=self.generator, device=self.device)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Draw fresh skills for the worlds in ``mask`` (all when ``None``)."""
        if mask is None:
            mask = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        fresh = sample_unit_sphere(self.num_envs, self.skill_dim, self.device, self.generator)
        self.skills.copy_(torch.where(mask.unsqueeze(-1), fresh, self.skills))
        self.steps_held.masked_fill_(mask, 0)
        self._redraw_holds(mask)

    def state_dict(self) -> dict:
        """Skills, counters, hold lengths and the random generator's state (for checkpoints)."""
        return {"skills": self.skills.clone(), "steps_held": self.steps_held.clone(),
                "hold_for": self.hold_for.clone(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` (shapes must match). The hold lengths are kept within this sampler's
        [min_steps_per_skill, n] (a resume that changed them, or a state from before them, holds for n)."""
        self.skills.copy_(state["skills"])
        self.steps_held.copy_(state["steps_held"])
        holds = state.get("hold_for", torch.full_like(self.hold_for, self.steps_per_skill)).to(self.hold_for)
        self.hold_for.copy_(holds.clamp(self.min_steps_per_skill, self.steps_per_skill))  # min = n: n everywhere
        self.generator.set_state(state["generator"])
