"""Shared fixtures: small CPU environments with real Newton/mujoco-warp physics."""

from __future__ import annotations

import pytest

from safe_skills.envs.ambidex_box_cfg import EnvCfg, ResetCfg, SafetyCfg, SimCfg


def make_env(num_envs: int = 4, seed: int = 0, deterministic_reset: bool = False, **safety_overrides):
    """An AmbidexBoxEnv on the CPU (imported lazily so collection stays fast)."""
    from safe_skills.envs.ambidex_box_env import AmbidexBoxEnv

    reset = ResetCfg(joint_noise=0.0, box_xy_noise=0.0, box_yaw_range=0.0) if deterministic_reset else ResetCfg()
    safety = SafetyCfg(**safety_overrides)
    return AmbidexBoxEnv(EnvCfg(num_envs=num_envs, reset=reset), SimCfg(), safety, device="cpu", seed=seed)


@pytest.fixture(scope="module")
def quiet_env():
    """Four worlds reset exactly to the home pose (no noise)."""
    return make_env(num_envs=4, deterministic_reset=True)
