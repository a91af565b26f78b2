"""Shared fixtures: small CPU environments with real Newton/mujoco-warp physics."""

from __future__ import annotations

import os

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # several workers share the cores: one torch thread each (and in the processes they start), or the
    # threads of one worker spin while another's hold the cores (measured: the suite took 1.7 x longer)
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)

from safe_skills.envs.ambidex_box_cfg import ActionCfg, EnvCfg, ResetCfg, SimCfg

NOISE_FREE_RESET = ResetCfg(joint_noise=0.0, box_x_noise=0.0, box_y_noise=0.0, box_yaw_noise=0.0,
                            box_yaw_quarter_turns=False)


def make_env(num_envs: int = 4, seed: int = 0, deterministic_reset: bool = False, action: str = "impedance",
             action_cfg: ActionCfg | None = None, decimation: int | None = None, physics_hz: float | None = None,
             episode_length: int | None = None, **safety_overrides):
    """An AmbidexBoxEnv on the CPU with the default scene unless told (imported lazily: collection stays fast).

    ``action`` picks the action type with its defaults; ``action_cfg``, when given, is the whole action config."""
    from safe_skills.envs.ambidex_box_env import AmbidexBoxEnv
    from safe_skills.envs.safety import SafetyCfg

    env_kwargs = {"num_envs": num_envs, "reset": NOISE_FREE_RESET if deterministic_reset else ResetCfg(),
                  "action": action_cfg or ActionCfg(type=action)}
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


SKILL_RUN = ["+experiment=sasd_eps005", "env.num_envs=4", "env.decimation=2", "env.episode_length=30",
             "skill.steps_per_skill=10", "device=cpu", "train.num_steps_per_env=8", "train.max_iterations=1"]
"""The one short training whose checkpoint the eval, hrl and resume tests share (T_train 30, n 10, eps 0.05)."""


@pytest.fixture(scope="session")
def skill_checkpoint(tmp_path_factory):
    """``checkpoints/latest.pt`` of one SASD iteration of four worlds, trained once per test session."""
    from cli_runner import run_cli

    run_dir = tmp_path_factory.mktemp("skills") / "run"
    proc = run_cli("train", *SKILL_RUN, f"hydra.run.dir={run_dir}", cwd=run_dir.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run_dir / "checkpoints" / "latest.pt"
