"""The learned goal-to-skill map on known cases: samples from a recorded rollout, the fit, the selection rule."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from safe_skills.config_utils import ConfigError
from safe_skills.skills.goal_to_skill import (GoalSkillSelector, GoalToSkillCfg, OutcomeSamples, feature_change,
                                              fit_outcome_model, outcome_samples, path_costs, stoppable_horizons,
                                              time_weights)

HORIZONS = (1, 2, 4)


class LinearOutcomes(nn.Module):
    """A known forward model: holding z for h steps moves the features by h * speed * W z."""

    def __init__(self, weight: torch.Tensor, speed: float = 0.01) -> None:
        super().__init__()
        self.weight, self.speed = weight, speed
        self.horizons = HORIZONS

    def forward(self, state: torch.Tensor, skill: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        steps = torch.tensor(self.horizons, dtype=skill.dtype).view(*([1] * (skill.dim() - 1)), -1, 1)
        return steps * self.speed * (skill @ self.weight.T).unsqueeze(-2), state


class SteepMoves(nn.Module):
    """A known forward model where a skill either stays or moves its full ``length`` (by the last horizon, evenly
    in time) along a steep diagonal: only skills whose direction in (z_0, z_1) is within 12 degrees of +-y move."""

    def __init__(self, length: float = 0.06) -> None:
        super().__init__()
        self.length, self.horizons = length, HORIZONS

    def forward(self, state: torch.Tensor, skill: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        direction = torch.nn.functional.normalize(skill[..., :2], dim=-1)
        moves = (direction[..., 0].abs() <= 0.2).unsqueeze(-1)
        end = torch.where(moves, self.length * direction, torch.zeros_like(direction))
        share = torch.tensor(self.horizons, dtype=skill.dtype) / self.horizons[-1]
        return share.view(-1, 1) * end.unsqueeze(-2), state


def test_feature_change_wraps_angles_only():
    later, earlier = torch.tensor([[0.5, 3.0]]), torch.tensor([[-0.5, -3.0]])
    change = feature_change(later, earlier, torch.tensor([False, True]))
    assert math.isclose(float(change[0, 0]), 1.0, rel_tol=1e-6)
    assert math.isclose(float(change[0, 1]), 6.0 - 2 * math.pi, rel_tol=1e-5)  # 6 rad is -0.28 rad the short way


def test_outcome_samples_of_a_hand_made_rollout():
    # one world, 5 steps: skill A on steps 0-2, skill B on step 3, which ended in a fault (a reset), skill C on 4
    steps = 5
    states = torch.arange(steps, dtype=torch.float32).view(steps, 1, 1)
    next_states = states + 1
    features = torch.arange(steps, dtype=torch.float32).view(steps, 1, 1) * 10  # x_t = 10 t
    next_features = features + 10
    skills = torch.tensor([[1.0], [1.0], [1.0], [2.0], [3.0]]).view(steps, 1, 1)
    segments = torch.tensor([0, 0, 0, 1, 2]).view(steps, 1)
    clean = torch.tensor([True, True, True, False, True]).view(steps, 1)
    samples = outcome_samples(states, next_states, features, next_features, skills, segments, clean, HORIZONS,
                              torch.tensor([False]))
    # step 3's own first step ended in the fault: no sample starts there; step 4 gives one of 1 step
    assert samples.states.flatten().tolist() == [0.0, 1.0, 2.0, 4.0]
    assert samples.observed.tolist() == [[True, True, False], [True, True, False], [True, False, False],
                                         [True, False, False]]
    assert samples.changes[0, :2, 0].tolist() == [10.0, 20.0]  # x after 1 and 2 steps of A from x = 0
    assert samples.changes[2, 0, 0] == 10.0 and samples.changes[0, 2, 0] == 0.0  # unobserved: zero
    assert samples.skills.flatten().tolist() == [1.0, 1.0, 1.0, 3.0]
    assert samples.state_changes.flatten().tolist() == [0.0, 0.0, 0.0, 0.0]  # no window of 4 steps was observed
    assert math.isclose(float(time_weights(HORIZONS).sum()), 1.0) and time_weights(HORIZONS).tolist() == [0.25, 0.25, 0.5]


def test_path_cost_prefers_the_skill_that_gets_there_and_stays():
    current, goal = torch.zeros(1, 2), torch.tensor([[0.04, 0.0]])
    # three candidates, positions after 1, 2, 4 steps: arrive and stop / pass through and go on / go away
    paths = torch.tensor([[[0.02, 0.0], [0.04, 0.0], [0.04, 0.0]],
                          [[0.02, 0.0], [0.04, 0.0], [0.08, 0.0]],
                          [[-0.02, 0.0], [-0.04, 0.0], [-0.08, 0.0]]]).unsqueeze(0)
    weights = time_weights(HORIZONS)
    cost = path_costs(paths, current, goal, torch.tensor([0.05, 0.05]), torch.tensor([False, False]), weights)
    assert cost.shape == (1, 3)
    assert cost[0].argsort().tolist() == [0, 1, 2]
    # a feature of scale 0 does not count; the position is one Euclidean distance
    yawed = torch.cat([paths, torch.full((1, 3, 3, 1), 3.0)], dim=-1)
    cost_yaw = path_costs(yawed, torch.zeros(1, 3), torch.tensor([[0.04, 0.0, 0.0]]), torch.tensor([0.05, 0.05, 0.0]),
                          torch.tensor([False, False, True]), weights)
    assert torch.allclose(cost, cost_yaw)


def test_selector_picks_the_skill_pointing_at_the_goal():
    # skills in 3-D; only the first two entries move the point, the third does nothing
    weight = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    selector = GoalSkillSelector(LinearOutcomes(weight), skill_dim=3, num_candidates=512, device="cpu", seed=0)
    angles = torch.linspace(0, 2 * math.pi, 9)[:-1]
    goal = 0.04 * torch.stack([torch.cos(angles), torch.sin(angles)], dim=-1)  # 4 cm away in 8 directions
    state, current = torch.zeros(8, 5), torch.zeros(8, 2)
    z = selector.choose(state, current, goal, torch.tensor([0.05, 0.05]), torch.tensor([False, False]))
    assert torch.allclose(z.norm(dim=-1), torch.ones(8), atol=1e-5)
    direction = z[:, :2] / z[:, :2].norm(dim=-1, keepdim=True)
    assert ((direction * goal / 0.04).sum(-1) > 0.97).all()  # heads for the goal
    # moves 4 steps x 0.01 x |z_xy|: about the distance to go, so |z_xy| near 1 (it stops there, not beyond)
    assert (z[:, :2].norm(dim=-1) > 0.8).all()
    # a goal 1 cm away: a slower skill (more of z in the idle third entry) is better than overshooting
    near = selector.choose(state[:1], current[:1], torch.tensor([[0.01, 0.0]]), torch.tensor([0.05, 0.05]),
                           torch.tensor([False, False]))
    assert float(near[0, :2].norm()) < 0.6 and float(near[0, 0]) > 0
    # the skill in use is a candidate: with one fresh candidate, the exact answer in use is kept
    single = GoalSkillSelector(LinearOutcomes(weight), skill_dim=3, num_candidates=1, device="cpu", seed=0)
    right = torch.tensor([[1.0, 0.0, 0.0]])
    kept = single.choose(state[:1], current[:1], goal[:1], torch.tensor([0.05, 0.05]), torch.tensor([False, False]),
                         in_use=right)
    assert torch.equal(kept, right)


def test_fit_recovers_a_known_linear_forward_model():
    gen = torch.Generator().manual_seed(0)
    weight = torch.tensor([[1.0, 0.0, 0.5], [0.0, -1.0, 0.0]])
    truth = LinearOutcomes(weight)
    skills = torch.nn.functional.normalize(torch.randn(3000, 3, generator=gen), dim=-1)
    states = torch.randn(3000, 4, generator=gen)
    changes = truth(states, skills)[0] + 0.0005 * torch.randn(3000, len(HORIZONS), 2, generator=gen)
    observed = torch.rand(3000, len(HORIZONS), generator=gen) < 0.8
    observed[:, 0] = True
    state_changes = torch.where(observed[:, -1:], 0.1 * skills[:, :1] * states, 0.0)  # a known next state too
    samples = OutcomeSamples(states, skills, torch.where(observed.unsqueeze(-1), changes, 0.0), observed,
                             state_changes, torch.arange(3000) % 20)
    cfg = GoalToSkillCfg(horizons=HORIZONS, hidden_dims=(64, 64), epochs=30, batch_size=256)
    model, report = fit_outcome_model(samples, cfg, seed=0)
    assert report.num_samples == 3000 and 0 < report.num_validation < 3000
    assert min(min(row) for row in report.validation_r2) > 0.95, report.validation_r2
    assert report.validation_state_r2 > 0.9
    # the fitted model chooses as the true one does
    selector = GoalSkillSelector(model, skill_dim=3, num_candidates=512, device="cpu", seed=1)
    goal = torch.tensor([[0.03, 0.03]])
    z = selector.choose(torch.zeros(1, 4), torch.zeros(1, 2), goal, torch.tensor([0.05, 0.05]),
                        torch.tensor([False, False]))
    moved = truth(torch.zeros(1, 4), z)[0][0, -1]
    assert float((moved - goal[0]).norm()) < 0.01


def test_pairs_of_skills_find_the_detour_a_single_skill_cannot():
    # the goal is 6 cm along +x, but skills move only along steep diagonals: one skill ends farther away than
    # staying (the greedy rule stays put), two (up-right then down-right) end 2.5 cm from it
    goal, scale, angular = torch.tensor([[0.06, 0.0]]), torch.tensor([0.05, 0.05]), torch.tensor([False, False])
    state, current = torch.zeros(1, 5), torch.zeros(1, 2)
    greedy = GoalSkillSelector(SteepMoves(), skill_dim=3, num_candidates=512, device="cpu", seed=0)
    z1 = greedy.choose(state, current, goal, scale, angular)
    moved1, _ = SteepMoves()(state, z1)
    assert float(moved1.abs().max()) == 0.0  # every moving skill's path averages farther than staying
    pairs = GoalSkillSelector(SteepMoves(), skill_dim=3, num_candidates=512, device="cpu", seed=0, plan_depth=2,
                              later_candidates=256)
    z2 = pairs.choose(state, current, goal, scale, angular)
    moved2, _ = SteepMoves()(state, z2)
    assert float(moved2[0, -1, 0]) > 0.0 and float(moved2[0, -1].norm()) > 0.05  # starts the detour, toward +x


def test_worlds_told_to_keep_their_skill_keep_it():
    weight = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    selector = GoalSkillSelector(LinearOutcomes(weight), skill_dim=3, num_candidates=64, device="cpu", seed=0)
    away = torch.tensor([[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])  # heads away from both goals
    goal = torch.tensor([[0.04, 0.0], [0.04, 0.0]])
    z = selector.choose(torch.zeros(2, 5), torch.zeros(2, 2), goal, torch.tensor([0.05, 0.05]),
                        torch.tensor([False, False]), in_use=away, keep=torch.tensor([True, False]))
    assert torch.equal(z[0], away[0]) and float(z[1, 0]) > 0.9


def test_scoring_in_chunks_of_worlds_chooses_as_scoring_at_once(monkeypatch):
    import safe_skills.skills.goal_to_skill as goal_to_skill

    gen = torch.Generator().manual_seed(3)
    model = goal_to_skill.SkillOutcomeModel(5, 3, HORIZONS, 2, (16,))
    state, current, goal = torch.randn(7, 5, generator=gen), torch.zeros(7, 2), 0.05 * torch.randn(7, 2, generator=gen)
    args = (state, current, goal, torch.tensor([0.05, 0.05]), torch.tensor([False, False]))
    chosen = []
    for limit in (1 << 18, 40):  # all 7 worlds at once; one world (8 x 5 pairs) at a time
        monkeypatch.setattr(goal_to_skill, "_MAX_EVALUATIONS", limit)
        selector = GoalSkillSelector(model, skill_dim=3, num_candidates=8, device="cpu", seed=0, plan_depth=2,
                                     later_candidates=5)
        chosen.append(selector.choose(*args))
    assert torch.equal(chosen[0], chosen[1])


def test_closest_path_cost_scores_the_least_distance_and_bad_values_are_refused():
    current, goal = torch.zeros(1, 2), torch.tensor([[0.04, 0.0]])
    # pass through the goal at step 2 and go on / creep towards it and stop 1 cm short
    paths = torch.tensor([[[0.02, 0.0], [0.04, 0.0], [0.08, 0.0]],
                          [[0.01, 0.0], [0.02, 0.0], [0.03, 0.0]]]).unsqueeze(0)
    scale, angular, weights = torch.tensor([0.05, 0.05]), torch.tensor([False, False]), time_weights(HORIZONS)
    closest = path_costs(paths, current, goal, scale, angular, weights, "closest")
    assert torch.allclose(closest, torch.tensor([[0.0, 0.2]]), atol=1e-6)  # in units of the 5 cm scale
    mean = path_costs(paths, current, goal, scale, angular, weights, "mean")
    assert mean[0, 1] < mean[0, 0]  # the time average prefers the skill that ends near the goal
    # pairs under `closest`: the best pair's closest approach, by either skill (a linear model that passes
    # through the goal gives ~0)
    weight = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    pairs = GoalSkillSelector(LinearOutcomes(weight), skill_dim=3, num_candidates=256, device="cpu", seed=0,
                              plan_depth=2, later_candidates=16, path_cost="closest")
    z = pairs.choose(torch.zeros(1, 5), current, goal, scale, angular)
    direction = z[0, :2] / z[0, :2].norm()
    assert float(direction[0]) > 0.9  # heads for it (the second skill may finish the way: not only |z_x| = 1)
    with pytest.raises(ValueError, match="path_cost"):
        GoalSkillSelector(LinearOutcomes(weight), skill_dim=3, num_candidates=4, device="cpu", path_cost="sum")
    with pytest.raises(ConfigError, match="eval.goal.learned.path_cost"):
        GoalToSkillCfg(path_cost="sum")


class PassOrStay(nn.Module):
    """A known forward model: skills with z_0 > 0.5 move the features along +x by 1 cm a step; all others stay."""

    horizons = HORIZONS

    def forward(self, state: torch.Tensor, skill: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        steps = torch.tensor(self.horizons, dtype=skill.dtype).view(-1, 1)
        moves = (skill[..., :1] > 0.5).to(skill.dtype).unsqueeze(-2)  # (..., 1, 1)
        along_x = torch.tensor([0.01, 0.0], dtype=skill.dtype)
        return moves * steps * along_x, state


@pytest.mark.parametrize("plan_depth", [1, 2])
def test_settle_within_scores_near_worlds_by_the_mean_so_they_stop_at_the_goal(plan_depth):
    # world 0 is 1 cm from its goal (0.2 tolerances), world 1 is 4 cm away; both along +x
    current, goal = torch.zeros(2, 2), torch.tensor([[0.01, 0.0], [0.04, 0.0]])
    scale, angular = torch.tensor([0.05, 0.05]), torch.tensor([False, False])
    args = (torch.zeros(2, 5), current, goal, scale, angular)
    kwargs = dict(skill_dim=3, num_candidates=64, device="cpu", seed=0, plan_depth=plan_depth, later_candidates=16)
    passes = GoalSkillSelector(PassOrStay(), path_cost="closest", **kwargs).choose(*args)[:, 0] > 0.5
    settles = GoalSkillSelector(PassOrStay(), path_cost="closest", settle_within=0.5, **kwargs).choose(*args)[:, 0] > 0.5
    assert settles[0].item() is False  # the near world stays (mean 0.2 against 0.35 passing through; pairs: 0.2, 0.475)
    if plan_depth == 1:  # (pairs under closest tie: staying first and passing second also scores 0)
        assert passes.tolist() == [True, True]  # closest: heading through the goal scores 0 for both worlds
        assert settles[1].item() is True  # the far world still heads on
    on_mean = GoalSkillSelector(PassOrStay(), path_cost="mean", settle_within=0.5, **kwargs).choose(*args)[:, 0] > 0.5
    assert on_mean[0].item() is False  # under mean the setting changes nothing
    with pytest.raises(ValueError, match="settle_within"):
        GoalSkillSelector(PassOrStay(), path_cost="closest", settle_within=float("nan"), **kwargs)
    for bad in (-0.1, float("inf")):
        with pytest.raises(ConfigError, match="eval.goal.learned.settle_within"):
            GoalToSkillCfg(settle_within=bad)


def test_a_skill_held_k_steps_stops_only_from_the_horizon_nearest_k():
    horizons = (1, 2, 4, 8, 16, 25)
    assert stoppable_horizons(horizons, 1).tolist() == [True] * 6
    assert stoppable_horizons(horizons, 5).tolist() == [False, False, True, True, True, True]
    assert stoppable_horizons(horizons, 25).tolist() == [False] * 5 + [True]
    assert stoppable_horizons(horizons, 60).tolist() == [False] * 5 + [True]
    # passing through the goal at step 2 does not count for a skill that is held 4 steps
    current, goal = torch.zeros(1, 2), torch.tensor([[0.04, 0.0]])
    paths = torch.tensor([[[0.02, 0.0], [0.04, 0.0], [0.08, 0.0]]]).unsqueeze(0)
    scale, angular, weights = torch.tensor([0.05, 0.05]), torch.tensor([False, False]), time_weights(HORIZONS)
    held = path_costs(paths, current, goal, scale, angular, weights, "closest", stoppable_horizons(HORIZONS, 4))
    assert torch.allclose(held, torch.tensor([[0.8]]), atol=1e-6)  # 4 cm past it, in units of 5 cm


@pytest.mark.parametrize("argv, message", [(["--planners", "sum"], "expected mean or closest"),
                                           (["--planners", "closest:-1"], "a number >= 0"),
                                           ([], "does not exist")])
def test_goal_planners_tool_names_a_bad_planner_or_checkpoint(argv, message, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    tool = Path(__file__).resolve().parents[1] / "tools" / "goal_planners.py"
    done = subprocess.run([sys.executable, str(tool), str(tmp_path / "missing.pt"), *argv], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode != 0 and message in done.stderr and "Traceback" not in done.stderr, done.stderr


class TurnOrStay(nn.Module):
    """A known forward model on (x, y, yaw): skills with z_0 > 0 turn the box by 0.1 rad a step and push it along +x
    by 1 cm a step (turning drags it off); all others stay."""

    horizons = HORIZONS

    def forward(self, state: torch.Tensor, skill: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        steps = torch.tensor(self.horizons, dtype=skill.dtype).view(-1, 1)
        turns = (skill[..., :1] > 0).to(skill.dtype).unsqueeze(-2)  # (..., 1, 1)
        return turns * steps * torch.tensor([0.01, 0.0, 0.1], dtype=skill.dtype), state


def test_rotation_weight_trades_the_goal_yaw_against_the_goal_position():
    # the box at its goal position, 0.4 rad short of the goal yaw: turning (4 steps: 0.4 rad, 4 cm off) or staying.
    # Tolerances 5 cm and 0.35 rad: turning costs 0.8 (position) against staying's 1.14 (yaw) with weight 1; with
    # weight 0.5 the yaw's unit is 0.7 rad, staying costs 0.57 and wins
    current, goal, angular = torch.zeros(1, 3), torch.tensor([[0.0, 0.0, 0.4]]), torch.tensor([False, False, True])
    weights = time_weights(HORIZONS)

    def chosen_turns(rotation_weight: float) -> bool:
        scale = torch.tensor([0.05, 0.05, 0.35 / rotation_weight])
        selector = GoalSkillSelector(TurnOrStay(), skill_dim=2, num_candidates=64, device="cpu", seed=0,
                                     path_cost="closest", settle_within=0.0)
        z = selector.choose(torch.zeros(1, 4), current, goal, scale, angular, hold=4)
        return bool(z[0, 0] > 0)

    assert path_costs(torch.tensor([[[[0.04, 0.0, 0.4]]]]), current, goal, torch.tensor([0.05, 0.05, 0.35]),
                      angular, weights[-1:], "closest").item() == pytest.approx(0.8, abs=1e-5)
    assert chosen_turns(1.0) and not chosen_turns(0.5)
    with pytest.raises(ConfigError, match="eval.goal.learned.rotation_weight"):
        GoalToSkillCfg(rotation_weight=0.0)
