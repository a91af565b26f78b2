"""The algorithm's typed settings: one default per key (the YAML mirrors the dataclasses), one check per value,
and SASD, SD and SafeRL as configurations of the add-ons; a discovery objective from the registry."""

from __future__ import annotations

import dataclasses

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir

from safe_skills.algorithms.settings import (DiscriminatorSettings, LagrangeSettings, SafetyCriticSettings,
                                             SASDSettings, sasd_settings)
from safe_skills.config_utils import ConfigError
from safe_skills.paths import config_dir


def _defaults(cls) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif dataclasses.is_dataclass(f.type if not isinstance(f.type, str) else None):
            out[f.name] = _defaults(f.type)
        else:
            value = f.default_factory()
            out[f.name] = _defaults(type(value)) if dataclasses.is_dataclass(value) else value
    return out


def test_the_yaml_holds_exactly_the_dataclass_defaults():
    algo = yaml.safe_load((config_dir() / "algo" / "sasd.yaml").read_text())
    ppo = algo.pop("ppo")
    expected = _defaults(SASDSettings)
    expected.pop("ppo")
    assert algo == expected
    assert ppo  # PPO's own arguments are checked by PPO


def test_unknown_or_bad_algorithm_keys_name_the_key_and_what_is_allowed():
    with pytest.raises(ConfigError, match=r"algo\.safety_critic\.actor_trm.*allowed keys.*actor_term"):
        sasd_settings({"safety_critic": {"actor_trm": "q"}})
    with pytest.raises(ConfigError, match="algo.safety_critic.actor_term='tanh'.*advantage, q, logit"):
        SafetyCriticSettings(actor_term="tanh")
    with pytest.raises(ConfigError, match="algo.discriminator.objective='csd'.*lsd, metra"):
        DiscriminatorSettings(objective="csd")
    with pytest.raises(ConfigError, match="algo.lagrange.lr"):
        LagrangeSettings(lr=0.0)
    with pytest.raises(ConfigError, match="algo.skill_discovery"):
        SASDSettings(skill_discovery=False, safety_enabled=False)


def _runner(tmp_path, *overrides):
    from safe_skills.commands.train import build_runner

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["env=pointmass", "env.num_envs=64", "device=cpu",
                                          "train.num_steps_per_env=8", *overrides])
    return build_runner(cfg, tmp_path / "run")


@pytest.mark.parametrize("experiment, discovery, safety", [("sasd_eps005", True, True), ("sd", True, False)])
def test_sasd_and_sd_are_configurations_of_the_add_ons(tmp_path, experiment, discovery, safety):
    runner = _runner(tmp_path, f"+experiment={experiment}")
    alg = runner.alg
    assert (alg.discovery is not None) is discovery and alg.safety.enabled is safety
    assert alg.symmetry is alg.safety.actor_term  # PPO's auxiliary-loss slot holds the safety add-on's term
    runner.learn(1)
    stats = alg.iteration_stats
    assert (stats["SASD/lambda"] > 0.0) is safety and "SASD/discovery_reward" in stats
    assert "SASD/cost_advantage_std" in stats if safety else "SASD/cost_advantage_std" not in stats


def test_metra_comes_from_the_objective_registry_and_trains(tmp_path):
    runner = _runner(tmp_path, "+experiment=sasd_eps005", "algo.discriminator.objective=metra")
    disc = runner.alg.discovery.discriminator
    assert type(disc).__name__ == "METRADiscriminator" and disc.log_dual.requires_grad
    before = disc.log_dual.detach().clone()
    runner.learn(1)
    assert not torch.equal(disc.log_dual.detach(), before)  # the multiplier is trained with the encoder
    assert runner.save_named("metra.pt").is_file()
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint

    frozen = FrozenSkills(read_skill_checkpoint(tmp_path / "run" / "checkpoints" / "metra.pt"), "cpu")
    assert type(frozen.discriminator).__name__ == "METRADiscriminator"
