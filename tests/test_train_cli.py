"""``safe-skills train`` end to end on the CPU: TensorBoard events, checkpoints, resume, bad input."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from cli_runner import run_cli

TRAIN = ["train", "+experiment=sasd_eps005", "env.num_envs=16", "env.decimation=2", "device=cpu",
         "train.num_steps_per_env=8"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("train") / "run"
    proc = run_cli(*TRAIN, "train.max_iterations=2", f"hydra.run.dir={run_dir}", cwd=run_dir.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "[train] iteration 2/2" in proc.stdout
    return run_dir


def test_two_iterations_write_events_and_checkpoints(trained):
    assert list(trained.glob("events.out.tfevents.*"))
    assert (trained / "checkpoints" / "latest.pt").is_file()
    assert (trained / ".hydra" / "config.yaml").is_file()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(trained))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    for tag in ("SASD/lambda", "SASD/mean_q_safe", "SASD/discovery_reward", "Safety/safety_rate",
                "Safety/violation_rate/workspace", "Loss/discriminator", "Loss/safety_critic",
                "Loss/surrogate", "Loss/safety_actor_term", "SASD/cost_advantage_std", "Perf/total_fps"):
        assert tag in tags, tag
    assert len(events.Scalars("SASD/lambda")) == 2
    ckpt = torch.load(trained / "checkpoints" / "latest.pt", weights_only=True)
    assert ckpt["iter"] == 2
    assert ckpt["lagrange"]["value"] >= 0.0


def test_resume_continues_at_iteration_3_with_the_same_lambda(trained, tmp_path):
    ckpt = torch.load(trained / "checkpoints" / "latest.pt", weights_only=True)
    proc = run_cli(*TRAIN, "train.max_iterations=3", f"resume={trained / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"after 2 iterations (lambda = {ckpt['lagrange']['value']:.4f})" in proc.stdout
    assert "[train] iteration 3/3" in proc.stdout and "iteration 1/" not in proc.stdout
    resumed = torch.load(tmp_path / "resumed" / "checkpoints" / "latest.pt", weights_only=True)
    assert resumed["iter"] == 3


def test_checkpoint_of_another_config_and_corrupt_files_are_refused(trained, tmp_path):
    latest = trained / "checkpoints" / "latest.pt"
    proc = run_cli(*TRAIN, "skill.dim=5", "train.max_iterations=3", f"resume={latest}",
                   f"hydra.run.dir={tmp_path / 'a'}", cwd=tmp_path)
    assert proc.returncode == 2 and "skill.dim: checkpoint 3, now 5" in proc.stderr
    # allowed to differ, the network shapes still cannot: the fingerprint refuses them after the env is built
    proc = run_cli(*TRAIN, "skill.dim=5", "train.max_iterations=3", f"resume={latest}", "resume_allow_changes=true",
                   f"hydra.run.dir={tmp_path / 'a'}", cwd=tmp_path)
    assert proc.returncode == 2 and "skill_dim: checkpoint 3, config 5" in proc.stderr
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a checkpoint at all")
    proc = run_cli(*TRAIN, f"resume={corrupt}", f"hydra.run.dir={tmp_path / 'b'}", cwd=tmp_path)
    assert proc.returncode == 2 and "cannot be read" in proc.stderr
    proc = run_cli(*TRAIN, f"resume={tmp_path / 'missing.pt'}", f"hydra.run.dir={tmp_path / 'c'}", cwd=tmp_path)
    assert proc.returncode == 2 and "does not exist" in proc.stderr


def test_bad_train_config_values_name_the_key(tmp_path):
    proc = run_cli(*TRAIN, "algo.epsilon=1.5", f"hydra.run.dir={tmp_path / 'a'}", cwd=tmp_path)
    assert proc.returncode == 2 and "algo.epsilon=1.5" in proc.stderr
    proc = run_cli(*TRAIN, "skill.steps_per_skill=400", f"hydra.run.dir={tmp_path / 'b'}", cwd=tmp_path)
    assert proc.returncode == 2 and "skill.steps_per_skill=400" in proc.stderr
    proc = run_cli("train", "+experiment=sasd_eps999", "device=cpu", cwd=tmp_path)
    assert proc.returncode != 0 and "sasd_eps999" in proc.stderr


def test_sd_baseline_keeps_lambda_at_zero(tmp_path):
    proc = run_cli("train", "+experiment=sd", "env.num_envs=16", "env.decimation=2", "device=cpu", "train.num_steps_per_env=8",
                   "train.max_iterations=1", f"hydra.run.dir={tmp_path / 'sd'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "SD (no safety term)" in proc.stdout
    ckpt = torch.load(tmp_path / "sd" / "checkpoints" / "latest.pt", weights_only=True)
    assert ckpt["lagrange"]["value"] == 0.0 and ckpt["fingerprint"]["safety_enabled"] is False


def test_noise_schedule_runs_resumes_and_reaches_the_frozen_skills(tmp_path):
    """policy.noise_schedule on the testbed: the policy's std falls as k rises over the iterations, a resume goes on
    with the k of its iteration, and the skills' frozen policy samples with the k the training ended with."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint

    base = ["train", "env=pointmass", "+experiment=sasd_eps005", "env.num_envs=32", "device=cpu",
            "policy.noise_schedule.final_scale=9", "policy.noise_schedule.iterations=2"]
    run_dir = tmp_path / "run"
    proc = run_cli(*base, "train.max_iterations=2", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    proc = run_cli(*base, "train.max_iterations=3", f"resume={run_dir / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    stds = []
    for folder in (run_dir, tmp_path / "resumed"):
        events = EventAccumulator(str(folder))
        events.Reload()
        stds += [e.value for e in events.Scalars("Policy/mean_std")]
    assert len(stds) == 3 and stds[1] < 0.75 * stds[0] and stds[2] < 0.75 * stds[0], stds  # k = 1, 5, 9
    skills = FrozenSkills(read_skill_checkpoint(tmp_path / "resumed" / "checkpoints" / "latest.pt"), "cpu")
    assert skills.actor.distribution.concentration_scale == 9.0  # the k of iteration 3 (index 2), held since 2
    for bad in ("policy.noise_schedule.final_scale=0.5", "policy.noise_schedule.iterations=0"):
        proc = run_cli(*base, bad, f"hydra.run.dir={tmp_path / 'bad'}", cwd=tmp_path)
        assert proc.returncode == 2 and bad.split("=")[0] in proc.stderr, proc.stderr[-2000:]
    proc = run_cli(*base, "policy.distribution=gaussian", f"hydra.run.dir={tmp_path / 'bad'}", cwd=tmp_path)
    assert proc.returncode == 2 and "policy.noise_schedule.final_scale" in proc.stderr


def test_continued_episodes_train_on_ambidex_and_bad_values_are_refused(tmp_path):
    """skill.continue_probability (with skill.min_steps_per_skill): a short AMBIDEX training logs the share of
    worlds on a continued episode and resumes with the sampler's holds; a probability outside [0, 1], a
    max_continued below 1, a min hold above n and continuation on the point mass are refused."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    base = ["train", "+experiment=sasd_eps005", "env.num_envs=4", "device=cpu", "env.episode_length=6",
            "skill.steps_per_skill=3", "train.num_steps_per_env=12"]
    run_dir = tmp_path / "run"
    proc = run_cli(*base, "skill.continue_probability=1.0", "skill.min_steps_per_skill=1", "train.max_iterations=2",
                   f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    events = EventAccumulator(str(run_dir))
    events.Reload()
    share = [e.value for e in events.Scalars("Episodes/continued_share")]
    # 24 steps of T = 6: every safe time-out goes on (at most 4 in a row), so worlds do run continued episodes
    assert len(share) == 2 and all(0.0 <= v <= 1.0 for v in share) and max(share) > 0.0, share
    ckpt = torch.load(run_dir / "checkpoints" / "latest.pt", weights_only=True)
    holds = ckpt["skill_sampler"]["hold_for"]
    assert holds.shape == (4,) and bool(((holds >= 1) & (holds <= 3)).all())
    proc = run_cli(*base, "skill.continue_probability=1.0", "skill.min_steps_per_skill=1", "train.max_iterations=3",
                   f"resume={run_dir / 'checkpoints' / 'latest.pt'}", f"hydra.run.dir={tmp_path / 'resumed'}",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    resumed = EventAccumulator(str(tmp_path / "resumed"))
    resumed.Reload()
    assert [e.step for e in resumed.Scalars("Episodes/continued_share")] == [3]  # still on after the resume
    for bad, key in (("skill.continue_probability=1.5", "skill.continue_probability"),
                     ("skill.max_continued=0", "skill.max_continued"),
                     ("skill.min_steps_per_skill=4", "skill.min_steps_per_skill")):  # above n = 3
        proc = run_cli(*base, bad, f"hydra.run.dir={tmp_path / 'bad'}", cwd=tmp_path)
        assert proc.returncode == 2 and key in proc.stderr and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    proc = run_cli("train", "env=pointmass", "+experiment=sasd_eps005", "device=cpu", "skill.continue_probability=0.5",
                   f"hydra.run.dir={tmp_path / 'bad_pm'}", cwd=tmp_path)
    assert proc.returncode == 2 and "env=ambidex_box only" in proc.stderr and "Traceback" not in proc.stderr
