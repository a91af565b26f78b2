"""Shared fixtures: small CPU environments with real Newton/mujoco-warp physics."""

from __future__ import annotations

import pytest

from safe_skills.envs.ambidex_box_cfg import ActionCfg, EnvCfg, ResetCfg, SimCfg

NOISE_FREE_RESET = ResetCfg(joint_noise=0.0, box_x_noise=0.0, box_y_noise=0.0, box_yaw_noise=0.0,
                            box_yaw_quarter_turns=False)


def make_env(num_envs: int = 4, seed: int = 0, deterministic_reset: bool = False, action: str = "impedance",
             decimation: int | None = None, physics_hz: float | None = None, episode_length: int | None = None,
             **safety_overrides):
    """An AmbidexBoxEnv on the CPU with the default scene unless told (imported lazily: collection stays fast)."""
    from safe_skills.envs.ambidex_box_env import AmbidexBoxEnv
    from safe_skills.envs.safety import SafetyCfg

    env_kwargs = {"num_envs": num_envs, "reset": NOISE_FREE_RESET if deterministic_reset else ResetCfg(),
                  "action": ActionCfg(type=action)}
    if decimation is not None:
        env_kwargs["decimation"] = decimation
    if episode_length is not None:
        env_kwargs["episode_length"] = episode_length
    sim = SimCfg() if physics_hz is None else SimCfg(physics_hz=physics_hz)
    return AmbidexBoxEnv(EnvCfg(**env_kwargs), sim, SafetyCfg(**safety_overrides), device="cpu", seed=seed)


@pytest.fixture(scope="module")
def quiet_env():
    """Four worlds reset exactly to the home pose (no noise)."""
    return make_env(num_envs=4, deterministic_reset=True)
