"""Networks of SASD beyond rsl-rl-lib's actor and critic."""

from safe_skills.models.discriminator import OBJECTIVES, SkillDiscriminator, build_discriminator
from safe_skills.models.safety_critic import SafetyCritic

__all__ = ["OBJECTIVES", "SafetyCritic", "SkillDiscriminator", "build_discriminator"]
