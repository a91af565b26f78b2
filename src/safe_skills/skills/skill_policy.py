"""A trained skill repertoire, frozen: pi(a|s,z) and phi(s) rebuilt from a ``safe-skills train`` checkpoint."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn

from rsl_rl.models import MLPModel
from safe_skills.models.discriminator import build_discriminator
from safe_skills.runners.checkpoints import CheckpointError, load_checkpoint

SKILLS_FORMAT = "safe-skills/sasd-1"


@dataclass
class SkillCheckpoint:
    """What a skills checkpoint says about itself."""

    path: Path
    payload: dict
    run_config: dict
    fingerprint: dict

    @property
    def skill_dim(self) -> int:
        """Dimension of z."""
        return int(self.fingerprint["skill_dim"])

    @property
    def steps_per_skill(self) -> int:
        """n_train, the skill duration the policy was trained with."""
        return int(self.run_config["skill"]["steps_per_skill"])

    @property
    def episode_length(self) -> int:
        """T_train."""
        return int(self.run_config["env"]["episode_length"])

    @property
    def label(self) -> str:
        """A short name: ``SASD eps=0.05`` or ``SD``, from the run's config."""
        algo = self.run_config.get("algo", {})
        return f"SASD eps={algo.get('epsilon'):g}" if algo.get("safety_enabled", True) else "SD"


_OLD_OBJECTIVE_NAMES = {"spectral_norm": "lsd", "metra_dual": "metra"}


def _upgrade(payload: dict) -> None:
    """Checkpoints written before the objective registry named the discriminator's constraint instead of its
    objective and stored METRA's multiplier for LSD too: read them as the registry's discriminators."""
    fp = payload["fingerprint"]
    if "discriminator_objective" not in fp and "discriminator_constraint" in fp:
        fp["discriminator_objective"] = _OLD_OBJECTIVE_NAMES[fp["discriminator_constraint"]]
        if fp["discriminator_objective"] == "lsd":
            payload["discriminator_state_dict"].pop("log_dual", None)
    fp.setdefault("discovery_dim", 12)  # before the point-mass testbed: the AMBIDEX box pose
    # before algo.discriminator.input_scale: the input was not scaled
    payload["discriminator_state_dict"].setdefault("input_scale", torch.ones(int(fp["discovery_dim"])))


def read_skill_checkpoint(path: str | Path) -> SkillCheckpoint:
    """Load and check a checkpoint written by ``safe-skills train`` (CPU tensors, ``weights_only``)."""
    payload = load_checkpoint(path, map_location="cpu")
    fp = payload["fingerprint"]
    if fp.get("format") != SKILLS_FORMAT:
        raise CheckpointError(f"checkpoint {path} has format {fp.get('format')!r}; expected {SKILLS_FORMAT!r} "
                              "(a checkpoint of `safe-skills train`)")
    for key in ("actor_state_dict", "discriminator_state_dict", "run_config", "model_cfg"):
        if key not in payload:
            raise CheckpointError(f"checkpoint {path} lacks {key!r}; write it with this version of `safe-skills train`")
    _upgrade(payload)
    return SkillCheckpoint(Path(path), payload, payload["run_config"], fp)


class FrozenSkills(nn.Module):
    """The skill policy pi(a|s,z) and the encoder phi(s) of a checkpoint, with gradients off.

    ``act(state, z)`` gives actions in the env's action space (the Gaussian mean unless ``stochastic``);
    ``encode(box_pose)`` gives phi. Neither is ever trained here.
    """

    def __init__(self, ckpt: SkillCheckpoint, device: str | torch.device) -> None:
        super().__init__()
        fp = ckpt.fingerprint
        self.state_dim, self.skill_dim, self.num_actions = int(fp["state_dim"]), ckpt.skill_dim, int(fp["num_actions"])
        actor_cfg = dict(ckpt.payload["model_cfg"]["actor"])
        actor_cfg.pop("class_name", None)
        example = TensorDict({"policy": torch.zeros(1, self.state_dim + self.skill_dim)}, batch_size=[1])
        self.actor = MLPModel(example, {"actor": ["policy"]}, "actor", self.num_actions, **actor_cfg)
        self.actor.load_state_dict(ckpt.payload["actor_state_dict"])
        set_progress = getattr(self.actor.distribution, "set_progress", None)
        if set_progress is not None:  # sampled actions with the noise of the last trained iteration (noise_schedule)
            set_progress(max(int(ckpt.payload.get("iter", 0)) - 1, 0))
        self.discriminator = build_discriminator(  # the factory SASD's skill-discovery add-on builds with
            fp["discriminator_objective"], int(fp["discovery_dim"]), self.skill_dim, fp["discriminator_hidden_dims"],
            heading_scale=float(ckpt.payload["discriminator_state_dict"].get("heading_scale", 0.0)),
        )
        self.discriminator.load_state_dict(ckpt.payload["discriminator_state_dict"])
        self.to(device)
        self.eval()
        self.requires_grad_(False)
        self._input = None

    @torch.no_grad()
    def act(self, state: torch.Tensor, skill: torch.Tensor, stochastic: bool = False) -> torch.Tensor:
        """a ~ pi(.|s, z) (its mean unless ``stochastic``), shape (N, num_actions)."""
        if state.shape[-1] != self.state_dim or skill.shape[-1] != self.skill_dim:
            raise ValueError(f"expected state ({self.state_dim}) and skill ({self.skill_dim}) inputs, "
                             f"got {state.shape[-1]} and {skill.shape[-1]}")
        obs = TensorDict({"policy": torch.cat([state, skill], dim=-1)}, batch_size=[state.shape[0]])
        return self.actor(obs, stochastic_output=stochastic)

    @torch.no_grad()
    def encode(self, box_pose: torch.Tensor) -> torch.Tensor:
        """phi(s) of 12-value box poses."""
        return self.discriminator(box_pose)

    @torch.no_grad()
    def goal_skill(self, box_pose: torch.Tensor, goal_pose: torch.Tensor) -> torch.Tensor:
        """z = (phi(g) - phi(s)) / ||phi(g) - phi(s)||: the skill that heads from s toward g (zero-shot)."""
        direction = self.encode(goal_pose) - self.encode(box_pose)
        return direction / direction.norm(dim=-1, keepdim=True).clamp_min(1e-8)
