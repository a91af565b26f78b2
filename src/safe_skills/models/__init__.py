"""Networks of SASD beyond rsl-rl-lib's actor and critic."""

from safe_skills.models.discriminator import SkillDiscriminator
from safe_skills.models.safety_critic import SafetyCritic

__all__ = ["SafetyCritic", "SkillDiscriminator"]
