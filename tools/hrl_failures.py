#!/usr/bin/env python3
"""Where and why the episodes of a trained `safe-skills hrl` policy fail: the control step of each episode's first
violation, the constraint, and the joint that was at its limit.

    python tools/hrl_failures.py CHECKPOINT [--num-envs 256] [--device cpu] [--act mean|sample|prior] [--skills S.pt]
                                 [--override KEY=VALUE ...] [--task NAME] [--out F.json]

CHECKPOINT is a `safe-skills hrl` checkpoint on frozen skills (its run config names the skills; run from the
project root when that path is relative). One episode per world (T = the task's horizon) with the high-level
policy's mean action (``mean``), a sample of it (``sample``), or, for a residual policy on the learned map, the
map's proposals alone (``prior``: omega's correction set to 0). Prints, and writes as JSON: the safety and success
rates; how many episodes first fail before T_train (the skills' training horizon, ``env.episode_length`` of their
run), between T_train and 2 T_train, and after; the constraints violated at the first failing step; for joint
position failures, which joints were beyond the safety threshold; for joint velocity failures, which joint was
fastest (over its top speed) at the end of the failing control step; and the box's yaw turned (from its start) at the
failing step, against that of the safe episodes at their end; how many episodes were within the task's tolerance
at the end of any control step (against the success rate, taken at the last one: the gap is what the policy lost by
not holding the box there); and the success rate by the goal's size: the yaw to
turn (|yaw_g - yaw_start|, in four bins of 45 degrees) and, for goals with a position, the distance to travel (in
four bins: 5 cm wide, the last to 22 cm, past the corner of the +-15 cm square). ``--skills`` names the skill checkpoint where the run's own path (often a GPU machine's /tmp)
does not exist here. ``--override`` changes a setting of the run's config for this rollout (a downstream set-up
choice such as ``task.hold_within=0.5``; the checkpoint's networks and map are kept). ``--task`` (with ``--act prior``)
follows another task's goals with the checkpoint's map: the task section of ``conf/task/NAME.yaml``, with the run's
``steps_per_skill``, ``episode_length``, ``hold_within``, ``hold_check``, ``max_switch_angle`` and
``switch_blend_steps`` (then ``--override``); omega's networks, which
were trained for the run's own task, are not loaded; ``--act sample`` with ``--task`` samples omega as a residual run
starts (no correction, its std ``algo.goal_map.std``): the first iteration's episodes. The map is the same for every box task (it predicts the box's
motion under each skill), so a map fitted at GPU scale for one task measures the map and the hold on the others.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import torch
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "src"))

from safe_skills.rotations import wrap_angle, yaw_of  # noqa: E402


SAME_SKILL_COSINE = 0.9  # consecutive skills closer than this (about 26 degrees) count as one run of a skill


def box_yaw(state: torch.Tensor) -> torch.Tensor:
    """The box's yaw from AMBIDEX's policy observation (its rotation matrix, row major, at entries 3-11)."""
    return torch.atan2(state[:, 6], state[:, 3])  # R10, R00


class StepRecorder:
    """Stands in for the base env under the hierarchical env: forwards everything, and keeps per world the
    first control step at which ``extras['unsafe']`` was set, with its constraint mask and the joint positions
    (normalised, at the end of that control step), over each world's first episode only."""

    def __init__(self, env, task=None) -> None:
        self._env = env
        n, dev = env.num_envs, env.device
        self.steps = 0
        self.first_step = torch.full((n,), -1, dtype=torch.long, device=dev)
        self.first_mask = torch.zeros(n, dtype=torch.long, device=dev)
        self.first_q = torch.zeros(n, env.num_actions, device=dev)
        self.first_qd = torch.zeros(n, env.num_actions, device=dev)
        self.first_yaw = torch.zeros(n, device=dev)
        self.start_yaw = box_yaw(env.get_observations()["policy"])
        self.yaw = torch.zeros(n, device=dev)
        self.episode_over = torch.zeros(n, dtype=torch.bool, device=dev)
        self.task = task
        """The downstream task: with it, ``ever_success`` marks the worlds whose box was within the task's tolerance
        at the end of some control step of the first episode, not only at its last one."""
        self.next_scene_key = f"next_{env.unwrapped.discovery_group}"
        self.ever_success = torch.zeros(n, dtype=torch.bool, device=dev)

    def __getattr__(self, name):
        return getattr(self._env, name)

    def step(self, actions):
        obs, rewards, dones, extras = self._env.step(actions)
        self.steps += 1
        nxt = extras["next_state"]
        live = ~self.episode_over
        turned = wrap_angle(box_yaw(nxt) - self.start_yaw)
        self.yaw = torch.where(live, turned, self.yaw)
        new = (extras["unsafe"] > 0) & (self.first_step < 0) & live
        self.first_step[new] = self.steps
        self.first_mask[new] = extras["constraint_mask"].long()[new]
        self.first_q[new] = nxt[new, 18:18 + self._env.num_actions]
        dofs = self._env.num_actions  # joint velocities over their top speeds follow the positions
        self.first_qd[new] = nxt[new, 18 + dofs:18 + 2 * dofs]
        self.first_yaw[new] = turned[new]
        if self.task is not None:
            self.ever_success |= self.task.success(extras[self.next_scene_key]) & live
        self.episode_over |= dones.to(torch.bool)
        return obs, rewards, dones, extras


def goal_sizes(env) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Per world, the yaw its goal asks the box to turn (rad, in [0, pi]) and the planar distance to its goal
    position (m; None for orientation goals), from the state at the episode's start."""
    task = env.task
    scene = env.env.get_observations()[env.env.unwrapped.discovery_group]
    start_yaw = yaw_of(scene[:, 3:12].reshape(-1, 3, 3))
    turn = wrap_angle(yaw_of(task.goal_rotation) - start_yaw).abs()
    offset = task.planar_offset(scene)
    return turn, (offset.norm(dim=-1) if offset is not None else None)


def bin_masks(values: torch.Tensor, edges: tuple[float, ...]):
    """(lo, hi, mask) per bin ``[edges[i], edges[i+1])`` of ``values`` (the last bin closed)."""
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        yield lo, hi, (values >= lo) & ((values <= hi) if i == len(edges) - 2 else (values < hi))


def binned_success(success: torch.Tensor, size: torch.Tensor, edges: tuple[float, ...]) -> dict[str, dict]:
    """Success rate and episode count per bin ``[edges[i], edges[i+1])`` of ``size`` (the last bin closed)."""
    out = {}
    for lo, hi, here in bin_masks(size, edges):
        count = int(here.sum())
        out[f"{lo:g}-{hi:g}"] = {"episodes": count,
                                 "success_rate": float(success[here].float().mean()) if count else None}
    return out


def share_by_bin(values: torch.Tensor, edges: tuple[float, ...]) -> dict[str, float | None]:
    """The share of ``values`` in each bin ``[edges[i], edges[i+1])`` (the last bin closed), and their count."""
    out: dict[str, float | None] = {"count": int(values.numel())}
    for lo, hi, here in bin_masks(values, edges):
        out[f"{lo:g} to {hi:g}"] = round(float(here.float().mean()), 4) if values.numel() else None
    return out


def main() -> None:
    """Parse the arguments, roll the policy out once per world, print and write the breakdown."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--act", choices=("mean", "sample", "prior"), default="mean")
    parser.add_argument("--seed", type=int, default=1234)
    parser.add_argument("--skills", default=None, help="the skills' checkpoint (default: the run config's)")
    parser.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                        help="change a setting of the run's config (e.g. task.hold_within=0.5); repeatable")
    parser.add_argument("--task", default=None, help="with --act prior or sample: another task's goals (conf/task/NAME.yaml), the run's map")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if args.task is not None and args.act == "mean":
        raise SystemExit("hrl_failures: --task follows another task with the map alone: use it with --act prior "
                         "(or sample)")

    from omegaconf import OmegaConf, open_dict

    from safe_skills.commands import hrl
    from safe_skills.config_utils import ConfigError
    from safe_skills.envs.safety.registry import CONSTRAINTS
    from safe_skills.runners.checkpoints import KEYS_ADDED_LATER, CheckpointError, load_checkpoint
    from safe_skills.skills.skill_policy import read_skill_checkpoint

    try:
        ckpt = load_checkpoint(args.checkpoint, map_location="cpu")
    except CheckpointError as error:
        raise SystemExit(f"hrl_failures: {error}") from None
    cfg = OmegaConf.create(ckpt["run_config"])
    with open_dict(cfg):
        for key, value in KEYS_ADDED_LATER.items():  # a run from before a task key ran as it says (e.g. no hold)
            if key.startswith("task.") and OmegaConf.select(cfg, key, default=None) is None:
                OmegaConf.update(cfg, key, value, merge=False)
        cfg.env.num_envs, cfg.device, cfg.seed = args.num_envs, args.device, args.seed
        cfg.resume = args.checkpoint
        cfg.log.summary_every = None
        if args.skills:
            cfg.skills = args.skills
        if args.task is not None:
            task_file = ROOT / "conf" / "task" / f"{args.task}.yaml"
            if not task_file.is_file():
                known = sorted(p.stem for p in (ROOT / "conf" / "task").glob("*.yaml"))
                raise SystemExit(f"hrl_failures: --task {args.task!r}: expected one of {', '.join(known)}")
            task = OmegaConf.load(task_file)
            for key in ("steps_per_skill", "episode_length", "hold_within", "hold_check", "max_switch_angle",
                        "switch_blend_steps"):
                task[key] = cfg.task.get(key, task.get(key))
            cfg.task = task
        for item in args.override:
            key, sep, value = item.partition("=")
            if not sep or not key:
                raise SystemExit(f"hrl_failures: --override {item!r}: expected KEY=VALUE")
            OmegaConf.update(cfg, key, yaml.safe_load(value), merge=False)
    if OmegaConf.select(cfg, "env.name") != "ambidex_box":
        raise SystemExit(f"{args.checkpoint} is a run on env {OmegaConf.select(cfg, 'env.name')!r}: this tool reads "
                         f"AMBIDEX's joint positions and box rotation (env ambidex_box)")
    if cfg.algo.get("name") != "hrl":
        raise SystemExit(f"{args.checkpoint} is not a checkpoint of `safe-skills hrl` on skills (algo {cfg.algo.name})")
    try:
        skill_ckpt = read_skill_checkpoint(cfg.skills)
        t_train, n_train = int(skill_ckpt.run_config["env"]["episode_length"]), int(skill_ckpt.steps_per_skill)
    except CheckpointError as error:
        hint = "" if args.skills else " (the run's own skills: name the repertoire here with --skills PATH)"
        raise SystemExit(f"hrl_failures: {error}{hint}") from None
    run_dir = Path(tempfile.mkdtemp(prefix="hrl_failures_"))
    try:
        runner, env, _ = hrl.build(cfg, run_dir)
    except ConfigError as error:  # e.g. --override task.hold_within=0.5 on raw-torque skills
        raise SystemExit(f"hrl_failures: {error}") from None
    if args.task is None:  # another task's goals: omega's networks (for the run's task) are not used by --act prior
        runner.load(args.checkpoint)
    residual = (cfg.algo.get("goal_map") or {}).get("use", "none") == "residual"
    if residual:
        hrl.use_goal_map(cfg, runner, env, run_dir)
    elif args.act == "prior" or args.task is not None:
        what = "--task" if args.task is not None else "--act prior"
        raise SystemExit(f"{what} needs a residual policy (algo.goal_map.use=residual)")
    if args.task is not None and args.act == "sample":  # omega as a residual run starts: no correction, its std
        from safe_skills.algorithms.goal_map_hrl import goal_map_settings, start_residual
        start_residual(runner.alg.actor, goal_map_settings(cfg.algo.goal_map)[0].std)
    goal_turn, goal_travel = goal_sizes(env)
    recorder = StepRecorder(env.env, env.task)
    env.env = recorder
    actor = runner.alg.actor
    actor.eval()
    obs = env.get_observations()
    env.outcomes.clear()
    high_steps = env.max_episode_length
    n = env.num_envs
    holding = env.hold_within > 0
    # per world, at its first failure: was the robot held in that high-level step, or in the one before it?
    held_at_failure = torch.zeros(n, dtype=torch.bool, device=env.device)
    released_at_failure = torch.zeros(n, dtype=torch.bool, device=env.device)
    held_before = torch.zeros(n, dtype=torch.bool, device=env.device)
    # the cosine between the skill a world ran and the one it switched to: at every switch of its first episode
    # before its first failure, and at the switch of the high-level step in which it first failed
    switch_cosines, cosine_at_failure = [], torch.full((n,), float("nan"), device=env.device)
    # per world, the control steps it has run on nearly the same skill (cosine > SAME_SKILL_COSINE to the one before,
    # the present high-level step included; a hold starts it again): at every high-level step of its first episode
    # up to its first failure, and at the high-level step of its first failure. The skills' training held each for
    # skill.steps_per_skill (n_train) steps, HRL may repeat one for many more
    same_run = torch.zeros(n, dtype=torch.long, device=env.device)
    same_runs, run_at_failure = [], torch.full((n,), -1, dtype=torch.long, device=env.device)
    previous_z = None
    with torch.inference_mode():
        for _ in range(high_steps):
            if args.act == "prior":
                action = torch.zeros(env.num_envs, env.num_actions, device=env.device)
            else:
                action = actor(obs, stochastic_output=args.act == "sample")
            failed_before = recorder.first_step >= 0
            live_before = ~recorder.episode_over
            scene = recorder.get_observations()[recorder.unwrapped.discovery_group]
            held_now = env.task.success(scene, env.hold_within) if holding else torch.zeros_like(held_before)
            obs, _, _, _ = env.step(action)
            new = (recorder.first_step >= 0) & ~failed_before
            z = env._in_use
            if previous_z is not None:  # switches between skills that ran: not into, during or out of a hold
                cosine = (previous_z * z).sum(-1).clamp(-1.0, 1.0)
                ran = live_before & ~failed_before & ~held_now & ~held_before
                switch_cosines.append(cosine[ran])
                cosine_at_failure = torch.where(new & ran, cosine, cosine_at_failure)
            if previous_z is None:
                same_run = torch.full_like(same_run, env.steps_per_skill)
            else:
                same_run = torch.where(cosine > SAME_SKILL_COSINE, same_run + env.steps_per_skill,
                                       torch.full_like(same_run, env.steps_per_skill))
            same_run = torch.where(held_now, torch.zeros_like(same_run), same_run)
            same_runs.append(same_run[live_before & ~failed_before & ~held_now])
            run_at_failure = torch.where(new & ~held_now, same_run, run_at_failure)
            previous_z = z.clone()
            held_at_failure |= new & held_now
            released_at_failure |= new & held_before & ~held_now
            held_before = held_now
    failed = recorder.first_step >= 0
    log = env.outcomes.log()
    names = list(CONSTRAINTS)
    by_constraint = {name: int(((recorder.first_mask[failed] >> bit) & 1).sum()) for bit, name in enumerate(names)}
    spec = getattr(recorder, "spec", None)
    joints = list(spec.joint_names) if spec is not None else [f"joint {i}" for i in range(recorder.num_actions)]
    threshold = float(OmegaConf.select(cfg, "safety.joint_position.fraction", default=0.95))
    on_limit = failed & (((recorder.first_mask >> names.index("joint_position")) & 1) > 0)
    over = recorder.first_q[on_limit].abs() >= threshold - 1e-3  # q at the step's end; the kernel checks every substep
    by_joint = {joints[j]: int(over[:, j].sum()) for j in range(len(joints)) if int(over[:, j].sum())}
    on_speed = failed & (((recorder.first_mask >> names.index("joint_velocity")) & 1) > 0)
    fastest = recorder.first_qd[on_speed].abs().argmax(dim=-1) if on_speed.any() else torch.zeros(0, dtype=torch.long)
    by_fastest = {joints[j]: int((fastest == j).sum()) for j in range(len(joints)) if int((fastest == j).sum())}
    steps = recorder.first_step[failed]
    cosine_bins = (-1.0, -0.5, 0.0, 0.5, 1.0)
    all_cosines = torch.cat(switch_cosines) if switch_cosines else torch.zeros(0)
    failing_cosines = cosine_at_failure[failed & ~cosine_at_failure.isnan()]
    success = env.outcomes.success.bool()
    run_bins = (0, n_train, 2 * n_train, 4 * n_train, max(8 * n_train, recorder.steps))
    all_runs = torch.cat(same_runs).float() if same_runs else torch.zeros(0)
    failing_runs = run_at_failure[failed & (run_at_failure > 0)].float()
    result = {
        "checkpoint": args.checkpoint, "act": args.act, "task": str(cfg.task.name), "overrides": args.override,
        "num_episodes": n, "horizon": recorder.steps,
        "t_train": t_train, "steps_per_skill": env.steps_per_skill,
        "safety_rate": 1.0 - float(failed.float().mean()),
        "success_rate": float(log["Task/success_rate"]),
        "success_at_any_step_rate": float(recorder.ever_success.float().mean()),
        "first_failure": {"before_t_train": int((steps <= t_train).sum()),
                          "t_train_to_2t_train": int(((steps > t_train) & (steps <= 2 * t_train)).sum()),
                          "after_2t_train": int((steps > 2 * t_train).sum())},
        "first_failure_steps": sorted(int(s) for s in steps),
        "first_failure_step_within_skill": {  # control step k of the n of its high-level step (0: right after a switch)
            str(k): int(((steps - 1) % env.steps_per_skill == k).sum()) for k in range(env.steps_per_skill)},
        # hold_within > 0: held from the start of the failing high-level step (a hold begun within it by
        # task.hold_check=step counts as other), or in the first skill after a hold
        "first_failure_hold": {"while_held": int(held_at_failure.sum()),
                               "first_skill_after_a_hold": int(released_at_failure.sum()),
                               "other": int((failed & ~held_at_failure & ~released_at_failure).sum())},
        "constraints_at_first_failure": by_constraint,
        "joints_past_threshold_at_first_failure": by_joint,  # joint-position failures only, q at the step's end
        # joint-velocity failures only: the joint fastest (over its top speed) at the end of the failing control
        # step, and that speed (the kernel checks every physics substep, so the peak may have passed)
        "fastest_joint_at_velocity_failure": by_fastest,
        "speed_over_top_at_velocity_failure": (round(float(recorder.first_qd[on_speed].abs().amax(-1).mean()), 3)
                                                if on_speed.any() else None),
        # the cosine z_before . z_after of the skill switch, between skills that ran (no hold at the boundary before
        # or after): over all such switches of each first episode up to its first failure, and at the switch of the
        # high-level step of each first failure (none for a failure in the first high-level step or around a hold)
        "switch_cosine_share": share_by_bin(all_cosines, cosine_bins),
        "switch_cosine_share_at_failure": share_by_bin(failing_cosines, cosine_bins),
        # the control steps run on nearly the same skill (cosine > 0.9 between consecutive ones, a hold ends a run)
        # at every high-level step up to the first failure, and at the failing one; bins of the skills' n_train
        "same_skill_cosine": SAME_SKILL_COSINE, "n_train": n_train,
        "same_skill_steps_share": share_by_bin(all_runs, run_bins),
        "same_skill_steps_share_at_failure": share_by_bin(failing_runs, run_bins),
        "abs_yaw_turned_at_failure_rad": float(recorder.first_yaw[failed].abs().mean()) if failed.any() else None,
        "abs_yaw_turned_safe_end_rad": float(recorder.yaw[~failed].abs().mean()) if (~failed).any() else None,
        "success_by_goal_turn_deg": binned_success(success, goal_turn.rad2deg(), (0, 45, 90, 135, 180)),
        "success_by_goal_travel_cm": (binned_success(success, 100 * goal_travel, (0, 5, 10, 15, 22))
                                      if goal_travel is not None else None),
    }
    print(json.dumps(result, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
