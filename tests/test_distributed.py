"""Data-parallel SASD through torch.distributed: two CPU processes (gloo) stay in lockstep."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import torch.multiprocessing as mp

OVERRIDES = ["+experiment=sasd_eps005", "env.num_envs=8", "env.decimation=2", "device=cpu", "train.num_steps_per_env=8",
             "env.episode_length=30", "skill.steps_per_skill=10"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world_size: int, port: int, out_dir: str) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world_size),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from hydra import compose, initialize_config_dir

    from safe_skills.commands.train import build_runner
    from safe_skills.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=OVERRIDES)
    runner = build_runner(cfg, Path(out_dir) / "run")
    runner.learn(2)
    alg = runner.alg
    state = {f"actor.{k}": v for k, v in alg.actor.state_dict().items()}
    state |= {f"critic.{k}": v for k, v in alg.critic.state_dict().items()}
    state |= {f"discriminator.{k}": v for k, v in alg.discovery.discriminator.state_dict().items()}
    state |= {f"safety_critic.{k}": v for k, v in alg.safety.critic.state_dict().items()}
    state["lambda"] = torch.tensor(alg.safety.multiplier.value)
    state["learning_rate"] = torch.tensor(alg.learning_rate)
    torch.save({"state": state, "observations": runner.env.get_observations()["state"].clone()},
               Path(out_dir) / f"rank{rank}.pt")
    torch.distributed.destroy_process_group()


def test_two_gloo_ranks_keep_identical_networks_and_lambda(tmp_path):
    mp.spawn(_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    # each rank simulated its own worlds ...
    assert not torch.allclose(r0["observations"], r1["observations"])
    # ... yet every network, normaliser, lambda and the adaptive learning rate agree after two updates
    assert r0["state"].keys() == r1["state"].keys()
    for key, value in r0["state"].items():
        assert torch.allclose(value.float(), r1["state"][key].float(), atol=1e-6, rtol=0), key
    assert float(r0["state"]["lambda"]) > 0.0  # the dual step happened (Q_safe starts above epsilon)
    # rank 0 alone wrote the run's checkpoints
    assert (tmp_path / "run" / "checkpoints" / "latest.pt").is_file()
