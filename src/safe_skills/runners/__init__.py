"""Training loops: rsl-rl-lib's OnPolicyRunner with safe checkpoints, resume and SASD logging."""

from safe_skills.runners.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from safe_skills.runners.sasd_runner import SASDRunner

__all__ = ["CheckpointError", "SASDRunner", "load_checkpoint", "save_checkpoint"]
