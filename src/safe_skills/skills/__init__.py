"""Skills: the latent prior p(z) and the composition scheme p(tau_z; n, T)."""

from safe_skills.skills.skill_sampler import SkillSampler, sample_unit_sphere

__all__ = ["SkillSampler", "sample_unit_sphere"]
