"""A learned goal-to-skill map: a forward model of what each frozen skill does, and model-predictive skill choice.

METRA's zero-shot rule z = normalise(phi(g) - phi(s)) works only where phi sees the goal's coordinates; on the
AMBIDEX box scene phi hardly sees the box's position (docs/results.md). Here the map is learned instead:

- :class:`SkillOutcomeModel` f(s, z) predicts the change of a few goal features (the box's x, y and yaw, or the
  point's x, y) after each of ``horizons`` control steps of holding skill z from state s, and the state reached
  after the last horizon L;
- :func:`fit_outcome_model` fits it by regression on transitions the frozen skills generated in the simulator
  (:func:`outcome_samples` turns a recorded rollout into (s, z, change) samples);
- :class:`GoalSkillSelector` chooses, at every re-plan, among K candidate skills on the unit sphere (and the skill
  in use) the one whose predicted path brings the features closest to the goal (:func:`path_costs`); with
  ``plan_depth`` 2 it scores pairs of skills, each held L steps (the second from the state the model predicts
  after the first), and keeps the first skill of the best pair: a detour the greedy rule cannot see (the box
  scene's skills move the box in x only while moving it in y) becomes visible.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import torch
from torch import nn

from safe_skills.config_utils import ConfigError, require
from safe_skills.rotations import wrap_angle
from safe_skills.skills.skill_sampler import sample_unit_sphere


PATH_COSTS = ("mean", "closest")
"""How :func:`path_costs` scores a predicted path."""


@dataclass
class GoalToSkillCfg:
    """Data, model and selection settings of the learned goal-to-skill map (``eval.goal.learned``)."""

    steps: int | None = None
    """Control steps of skills from the prior recorded per world for the training data (null: the goal horizon)."""
    durations: tuple[int, int] = (1, 50)
    """Each recorded skill is held for a uniform random number of control steps in [low, high]."""
    horizons: tuple[int, ...] = (1, 2, 4, 8, 16, 25)
    """The model predicts the change after each of these many control steps of one skill."""
    candidates: int = 64
    """Skills on the unit sphere scored at every re-plan (fresh ones each time), besides the skill in use."""
    plan_depth: int = 2
    """1: score single skills; 2: score pairs (the first of ``candidates``, then one of ``later_candidates``)."""
    later_candidates: int = 32
    """plan_depth 2: second skills scored after each first one (fresh, the same for every world and first skill)."""
    path_cost: str = "closest"
    """How a predicted path is scored (:func:`path_costs`): ``mean``, its time-averaged distance to the goal (skills
    that get there soon and stay), or ``closest``, its least distance at the horizons the skill can stop at, from
    the re-planning interval on, for it is held that long (skills that head straight through the goal). On the
    testbed ``closest`` reached all goals where ``mean`` reached half; on AMBIDEX's pose goals ``mean`` did better,
    the box going on moving after a switch (docs/eval.md); with ``settle_within`` 1 ``closest`` is the default
    (docs/results.md, "Stopping at the goal")."""
    settle_within: float = 1.0
    """Worlds whose features are within this many goal tolerances of the goal score paths by ``mean`` whatever
    ``path_cost`` says: near the goal the skill that gets there and stays wins over one that passes through
    (``closest`` far away, ``mean`` near; 0: off). On AMBIDEX's position goals 1 reached 0.51-0.60 where ``mean``
    reached 0.30-0.34 and ``closest`` alone 0.24-0.52 (docs/results.md)."""
    rotation_weight: float = 1.0
    """Pose goals: the weight of the yaw error against the position error in the cost, whose units are the
    position tolerance and the rotation tolerance / ``rotation_weight`` (1: both tolerances count alike; below 1
    the planner keeps the box near its goal position while it turns it). Position and orientation goals have one
    term only, which this does not change."""
    practice_rounds: int = 1
    """After the first fit: rounds of following practice goals (other goals than the measured ones) with the map,
    each ``steps`` long, whose transitions are added before fitting again (0: the prior's data alone)."""
    practice_replan_every: int = 5
    """Re-planning interval (control steps) while practising."""
    hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden layers of the forward model."""
    epochs: int = 60
    batch_size: int = 512
    learning_rate: float = 1e-3
    validation_share: float = 0.1
    """Share of the recorded worlds held out to report the model's fit."""

    def __post_init__(self) -> None:
        key = "eval.goal.learned"
        require(self.steps is None or self.steps >= 1, f"{key}.steps", self.steps, "an integer >= 1 or null")
        low, high = self.durations
        require(1 <= low <= high, f"{key}.durations", list(self.durations), "[low, high] with 1 <= low <= high")
        require(len(self.horizons) > 0 and all(h >= 1 for h in self.horizons)
                and list(self.horizons) == sorted(set(self.horizons)), f"{key}.horizons", list(self.horizons),
                "a non-empty increasing list of integers >= 1")
        require(self.candidates >= 1, f"{key}.candidates", self.candidates, "an integer >= 1")
        require(self.plan_depth in (1, 2), f"{key}.plan_depth", self.plan_depth, "1 or 2")
        require(self.later_candidates >= 1, f"{key}.later_candidates", self.later_candidates, "an integer >= 1")
        require(self.path_cost in PATH_COSTS, f"{key}.path_cost", self.path_cost, " or ".join(PATH_COSTS))
        require(math.isfinite(self.settle_within) and self.settle_within >= 0, f"{key}.settle_within",
                self.settle_within, "a number >= 0 (goal tolerances; 0: off)")
        require(math.isfinite(self.rotation_weight) and self.rotation_weight > 0, f"{key}.rotation_weight",
                self.rotation_weight, "a number > 0 (1: the two tolerances count alike)")
        require(self.practice_rounds >= 0, f"{key}.practice_rounds", self.practice_rounds, "an integer >= 0")
        require(self.practice_replan_every >= 1, f"{key}.practice_replan_every", self.practice_replan_every,
                "an integer >= 1")
        require(len(self.hidden_dims) > 0 and all(h >= 1 for h in self.hidden_dims), f"{key}.hidden_dims",
                list(self.hidden_dims), "a non-empty list of integers >= 1")
        require(self.epochs >= 1, f"{key}.epochs", self.epochs, "an integer >= 1")
        require(self.batch_size >= 1, f"{key}.batch_size", self.batch_size, "an integer >= 1")
        require(self.learning_rate > 0, f"{key}.learning_rate", self.learning_rate, "a number > 0")
        require(0.0 <= self.validation_share < 1.0, f"{key}.validation_share", self.validation_share,
                "a share in [0, 1)")


@dataclass
class OutcomeSamples:
    """(s, z, change) samples: the change of the goal features after each horizon, where it was observed."""

    states: torch.Tensor
    """(M, S) the state where the skill was (or went on being) held."""
    skills: torch.Tensor
    """(M, d) the skill."""
    changes: torch.Tensor
    """(M, H, F) feature change after each horizon (0 where not observed)."""
    observed: torch.Tensor
    """(M, H) bool: the skill was held for that many steps from this state without a reset."""
    state_changes: torch.Tensor
    """(M, S) s_{t+L} - s_t after the last horizon L (0 where not observed)."""
    worlds: torch.Tensor
    """(M,) the world each sample came from (to hold out whole worlds)."""

    def __len__(self) -> int:
        return self.states.shape[0]

    def subset(self, mask: torch.Tensor) -> OutcomeSamples:
        """The samples where ``mask`` is True."""
        return OutcomeSamples(self.states[mask], self.skills[mask], self.changes[mask], self.observed[mask],
                              self.state_changes[mask], self.worlds[mask])

    @staticmethod
    def concat(parts: list[OutcomeSamples]) -> OutcomeSamples:
        """The samples of several recordings, their worlds numbered apart."""
        offset, worlds = 0, []
        for part in parts:
            worlds.append(part.worlds + offset)
            offset += int(part.worlds.max()) + 1 if len(part) else 0
        return OutcomeSamples(*(torch.cat([getattr(p, name) for p in parts]) for name in
                                ("states", "skills", "changes", "observed", "state_changes")), torch.cat(worlds))


def feature_change(later: torch.Tensor, earlier: torch.Tensor, angular: torch.Tensor) -> torch.Tensor:
    """``later - earlier``, with the ``angular`` features' differences wrapped into [-pi, pi)."""
    change = later - earlier
    return torch.where(angular, wrap_angle(change), change)


def outcome_samples(states: torch.Tensor, next_states: torch.Tensor, features: torch.Tensor,
                    next_features: torch.Tensor, skills: torch.Tensor, segments: torch.Tensor, clean: torch.Tensor,
                    horizons: tuple[int, ...], angular: torch.Tensor) -> OutcomeSamples:
    """Samples of a recorded rollout of T steps in N worlds.

    ``states`` and ``next_states`` (T, N, S) are s_t and s_{t+1} (before any reset); ``features`` and
    ``next_features`` (T, N, F) their goal features; ``skills`` (T, N, d) the skill acted on at step t;
    ``segments`` (T, N) an id that changes whenever a new skill starts or the world was reset before step t (a
    window of steps with one id is one skill held from one state); ``clean`` (T, N) False where step t ended in a
    fault (its s_{t+1} is not a state the skill reached). The change after h steps from step t is
    ``next_features[t + h - 1] - features[t]``; a sample is every (t, world) whose first horizon was observed.
    """
    steps, n = segments.shape
    num_h = len(horizons)
    changes = torch.zeros(steps, n, num_h, features.shape[-1], device=features.device)
    observed = torch.zeros(steps, n, num_h, dtype=torch.bool, device=features.device)
    state_changes = torch.zeros_like(states)
    for i, h in enumerate(horizons):
        if h > steps:
            continue
        last = slice(h - 1, steps)  # the last step of the window that starts at t
        change = feature_change(next_features[last], features[: steps - h + 1], angular)
        ok = (segments[: steps - h + 1] == segments[last]) & clean[last] & torch.isfinite(change).all(-1)
        if i == num_h - 1:
            state_change = next_states[last] - states[: steps - h + 1]
            ok &= torch.isfinite(state_change).all(-1)
            state_changes[: steps - h + 1] = torch.where(ok.unsqueeze(-1), state_change, torch.zeros_like(state_change))
        observed[: steps - h + 1, :, i] = ok
        changes[: steps - h + 1, :, i] = torch.where(ok.unsqueeze(-1), change, torch.zeros_like(change))
    keep = observed[:, :, 0]
    worlds = torch.arange(n, device=features.device).expand(steps, n)
    return OutcomeSamples(states[keep], skills[keep], changes[keep], observed[keep], state_changes[keep],
                          worlds[keep])


class SkillOutcomeModel(nn.Module):
    """f(s, z): the predicted change of F goal features after each of H horizons (..., H, F), and the state
    reached after the last horizon (..., S).

    Inputs are standardised with the training data's statistics and outputs scaled by its spread per horizon and
    feature (and per state entry), all kept as buffers (so the model moves between devices whole)."""

    def __init__(self, state_dim: int, skill_dim: int, horizons: tuple[int, ...], num_features: int,
                 hidden_dims: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        self.horizons, self.num_features, self.state_dim = tuple(int(h) for h in horizons), int(num_features), state_dim
        layers: list[nn.Module] = []
        width = state_dim + skill_dim
        for hidden in hidden_dims:
            layers += [nn.Linear(width, hidden), nn.ELU()]
            width = hidden
        layers.append(nn.Linear(width, len(self.horizons) * self.num_features + state_dim))
        self.net = nn.Sequential(*layers)
        self.register_buffer("input_mean", torch.zeros(state_dim + skill_dim))
        self.register_buffer("input_std", torch.ones(state_dim + skill_dim))
        self.register_buffer("output_std", torch.ones(len(self.horizons), self.num_features))
        self.register_buffer("state_change_std", torch.ones(state_dim))

    def normalised(self, state: torch.Tensor, skill: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The network's raw outputs, in units of the training data's spread: changes (..., H, F), state (..., S)."""
        out = self.net((torch.cat([state, skill], dim=-1) - self.input_mean) / self.input_std)
        changes, state_change = out[..., : -self.state_dim], out[..., -self.state_dim:]
        return changes.unflatten(-1, (len(self.horizons), self.num_features)), state_change

    def forward(self, state: torch.Tensor, skill: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted feature changes (..., H, F) of holding ``skill`` from ``state``, and the state (..., S) it
        reaches after the last horizon."""
        changes, state_change = self.normalised(state, skill)
        return changes * self.output_std, state + state_change * self.state_change_std

    def to_state(self) -> dict:
        """Its weights and shape: what :meth:`from_state` rebuilds it from (kept in checkpoints and map files)."""
        return {"model": self.state_dict(), "state_dim": self.state_dim,
                "skill_dim": self.input_mean.numel() - self.state_dim, "horizons": list(self.horizons),
                "num_features": self.num_features,
                "hidden_dims": [layer.out_features for layer in self.net if isinstance(layer, nn.Linear)][:-1]}

    @classmethod
    def from_state(cls, state: dict, device: torch.device | str) -> SkillOutcomeModel:
        """The frozen model :meth:`to_state` describes, on ``device``."""
        model = cls(int(state["state_dim"]), int(state["skill_dim"]), tuple(state["horizons"]),
                    int(state["num_features"]), tuple(state["hidden_dims"])).to(device)
        model.load_state_dict(state["model"])
        model.eval()
        model.requires_grad_(False)
        return model


@dataclass
class FitReport:
    """How well the forward model fits: sizes, time and the held-out error per horizon."""

    num_samples: int
    num_validation: int
    seconds: float
    validation_rmse: list[list[float]] = field(default_factory=list)
    """(H, F) root mean squared error of the held-out samples' changes."""
    validation_r2: list[list[float]] = field(default_factory=list)
    """(H, F) share of the held-out changes' variance the model explains."""
    validation_state_r2: float = float("nan")
    """Share of the variance of the held-out state changes after the last horizon explained (all entries)."""

    def as_dict(self) -> dict:
        """A JSON-ready dict."""
        return {"num_samples": self.num_samples, "num_validation": self.num_validation,
                "fit_seconds": round(self.seconds, 1), "validation_rmse": self.validation_rmse,
                "validation_r2": self.validation_r2, "validation_state_r2": round(self.validation_state_r2, 3)}


def fit_outcome_model(samples: OutcomeSamples, cfg: GoalToSkillCfg, *, seed: int = 0) -> tuple[SkillOutcomeModel,
                                                                                               FitReport]:
    """Fit f(s, z) by masked mean-squared regression on ``samples`` (whole worlds held out for the report)."""
    if len(samples) == 0:
        raise ConfigError("eval.goal.learned: no samples were recorded (more steps or worlds are needed)")
    t0 = time.perf_counter()
    gen = torch.Generator(device="cpu").manual_seed(int(seed) + 4242)
    dev = samples.states.device
    num_worlds = int(samples.worlds.max()) + 1
    held = torch.randperm(num_worlds, generator=gen)[: int(round(cfg.validation_share * num_worlds))].to(dev)
    is_val = torch.isin(samples.worlds, held)
    train, val = samples.subset(~is_val), samples.subset(is_val)
    if len(train) == 0:
        train = samples
    with torch.random.fork_rng(devices=[]):  # the same samples and seed give the same model
        torch.manual_seed(int(seed) + 4243)
        model = SkillOutcomeModel(samples.states.shape[-1], samples.skills.shape[-1], cfg.horizons,
                                  samples.changes.shape[-1], cfg.hidden_dims).to(dev)
    # the input's statistics per part, without a concatenated copy of every sample (4 M samples: 0.7 GB)
    model.input_mean.copy_(torch.cat([train.states.mean(0), train.skills.mean(0)]))
    model.input_std.copy_(torch.cat([train.states.std(0), train.skills.std(0)]).clamp_min(1e-4) if len(train) > 1
                          else torch.ones_like(model.input_std))
    model.output_std.copy_(_spread(train.changes, train.observed.unsqueeze(-1)))
    model.state_change_std.copy_(_spread(train.state_changes, train.observed[:, -1:]))
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    m = len(train)
    for _ in range(cfg.epochs):
        order = torch.randperm(m, generator=gen).to(dev)
        for start in range(0, m, cfg.batch_size):
            idx = order[start: start + cfg.batch_size]
            loss = _masked_loss(model, train.subset(idx))
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    model.eval()
    model.requires_grad_(False)
    rmse, r2, state_r2 = _held_out_error(model, val if len(val) else train)
    return model, FitReport(len(samples), len(val), time.perf_counter() - t0, rmse, r2, state_r2)


def _spread(values: torch.Tensor, observed: torch.Tensor) -> torch.Tensor:
    """Root mean square of ``values`` over the samples where ``observed`` (broadcast), at least 1e-4."""
    weight = observed.float().expand_as(values)
    return ((values ** 2 * weight).sum(0) / weight.sum(0).clamp_min(1.0)).sqrt().clamp_min(1e-4)


def _masked_loss(model: SkillOutcomeModel, batch: OutcomeSamples) -> torch.Tensor:
    """Mean squared error in units of each output's spread, over the observed horizons, plus that of the state
    after the last horizon where it was observed."""
    changes, state_change = model.normalised(batch.states, batch.skills)
    mask = batch.observed.unsqueeze(-1).float()
    error = (changes - batch.changes / model.output_std) ** 2
    loss = (error * mask).sum() / (mask.sum() * error.shape[-1]).clamp_min(1.0)
    last = batch.observed[:, -1:].float()
    state_error = (state_change - batch.state_changes / model.state_change_std) ** 2
    return loss + (state_error * last).sum() / (last.sum() * state_error.shape[-1]).clamp_min(1.0)


@torch.no_grad()
def _held_out_error(model: SkillOutcomeModel, samples: OutcomeSamples
                    ) -> tuple[list[list[float]], list[list[float]], float]:
    """RMSE and R^2 per horizon and feature over ``samples``' observed changes, and the R^2 of the state changes
    after the last horizon (pooled over the entries, each in units of its spread)."""
    predicted, next_state = model(samples.states, samples.skills)
    mask = samples.observed.unsqueeze(-1).float()
    count = mask.sum(0).clamp_min(1.0)
    mse = (((predicted - samples.changes) ** 2) * mask).sum(0) / count
    mean = (samples.changes * mask).sum(0) / count
    var = (((samples.changes - mean) ** 2) * mask).sum(0) / count
    r2 = 1.0 - mse / var.clamp_min(1e-12)
    last = samples.observed[:, -1]
    state_r2 = float("nan")
    if last.sum() > 1:
        true = samples.state_changes[last] / model.state_change_std
        error = (next_state[last] - samples.states[last]) / model.state_change_std - true
        state_r2 = float(1.0 - error.pow(2).mean() / (true - true.mean(0)).pow(2).mean().clamp_min(1e-12))
    return ([[round(float(v), 5) for v in row] for row in mse.sqrt()],
            [[round(float(v), 3) for v in row] for row in r2], state_r2)


def time_weights(horizons: tuple[int, ...], device: torch.device | str = "cpu") -> torch.Tensor:
    """(H,) the share of the path each horizon stands for: (h_i - h_{i-1}) / h_H, with h_0 = 0."""
    h = torch.tensor((0,) + tuple(horizons), dtype=torch.float32, device=device)
    return (h[1:] - h[:-1]) / h[-1]


def goal_distances(points: torch.Tensor, goal: torch.Tensor, scale: torch.Tensor, angular: torch.Tensor
                   ) -> torch.Tensor:
    """Distance of feature vectors ``points`` (..., F) to ``goal`` (broadcast), each feature's error divided by its
    ``scale`` (F,) (0: the feature does not count), angular ones wrapped: features 0 and 1 (a position in the
    plane) form one Euclidean distance, every further one adds its absolute error."""
    error = feature_change(goal.expand_as(points), points, angular)
    weights = torch.where(scale > 0, 1.0 / scale.clamp_min(1e-12), torch.zeros_like(scale))
    error = error * weights
    return error[..., :2].norm(dim=-1) + error[..., 2:].abs().sum(-1)


def path_costs(predicted: torch.Tensor, current: torch.Tensor, goal: torch.Tensor, scale: torch.Tensor,
               angular: torch.Tensor, weights: torch.Tensor, how: str = "mean",
               stoppable: torch.Tensor | None = None) -> torch.Tensor:
    """Cost of each candidate skill from its predicted distance to the goal along its path.

    ``predicted`` (N, K, H, F) are the predicted feature changes of K candidates, ``current`` and ``goal`` (N, F)
    the features now and at the goal, ``weights`` (H,) the share of the path each horizon stands for
    (:func:`time_weights`); distances as :func:`goal_distances` measures them. ``how``: ``mean``, the time average
    along the path (favours skills that get there soon and stay over ones that pass through it), or ``closest``,
    the least distance at the horizons where ``stoppable`` (H,) bool is True (all when None).
    """
    return reduce_path(path_distances(predicted, current, goal, scale, angular), weights, how, stoppable)


def path_distances(predicted: torch.Tensor, current: torch.Tensor, goal: torch.Tensor, scale: torch.Tensor,
                   angular: torch.Tensor) -> torch.Tensor:
    """(N, K, H) the distance to the goal (:func:`goal_distances`) at each horizon of K candidates' predicted paths:
    ``predicted`` (N, K, H, F) feature changes from ``current`` (N, F), ``goal`` (N, F)."""
    return goal_distances(current[:, None, None, :] + predicted, goal[:, None, None, :], scale, angular)


def reduce_path(distances: torch.Tensor, weights: torch.Tensor, how: str,
                stoppable: torch.Tensor | None = None) -> torch.Tensor:
    """(...) one cost from distances (..., H) at the horizons: their ``weights``-average (``mean``) or their least
    where ``stoppable`` (``closest``)."""
    if how == "mean":
        return (distances * weights).sum(-1)
    if stoppable is not None:
        distances = distances.masked_fill(~stoppable, float("inf"))
    return distances.min(dim=-1).values


def stoppable_horizons(horizons: tuple[int, ...], hold: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """(H,) bool: the horizons a skill held for at least ``hold`` steps can stop at, the last horizon <= ``hold``
    (the nearest one the model predicts) and every later one."""
    h = torch.tensor(horizons, device=device)
    first = int((h <= max(int(hold), 1)).sum()) - 1
    return torch.arange(len(horizons), device=device) >= max(first, 0)


_MAX_EVALUATIONS = 1 << 18
"""Forward-model evaluations (world x candidate) scored in one batch by :class:`GoalSkillSelector`."""


class GoalSkillSelector:
    """Model-predictive skill choice: at a re-plan, the candidate skill of least predicted cost.

    The candidates are ``num_candidates`` fresh skills from the unit sphere (the same for every world) and each
    world's skill in use. With ``plan_depth`` 1 a candidate's cost is :func:`path_costs`; with 2, the least mean of
    its own path cost and that of a second skill (one of ``later_candidates``) held from the state the model
    predicts it reaches, starting where it ends (with ``path_cost`` ``closest``: the pair's least distance). Worlds
    within ``settle_within`` (in the goal's scale) of their goal are scored by ``mean`` whatever ``path_cost`` is."""

    def __init__(self, model: SkillOutcomeModel, skill_dim: int, num_candidates: int, device: torch.device | str,
                 seed: int = 0, plan_depth: int = 1, later_candidates: int = 32, path_cost: str = "mean",
                 settle_within: float = 0.0) -> None:
        if path_cost not in PATH_COSTS:
            raise ValueError(f"path_cost={path_cost!r}: expected one of {PATH_COSTS}")
        if not (math.isfinite(settle_within) and settle_within >= 0):
            raise ValueError(f"settle_within={settle_within!r}: expected a number >= 0")
        self.model, self.skill_dim, self.num_candidates = model, int(skill_dim), int(num_candidates)
        self.plan_depth, self.later_candidates, self.path_cost = int(plan_depth), int(later_candidates), path_cost
        self.settle_within = float(settle_within)
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed) + 313)
        self.weights = time_weights(model.horizons, self.device)

    @torch.no_grad()
    def choose(self, state: torch.Tensor, current: torch.Tensor, goal: torch.Tensor, scale: torch.Tensor,
               angular: torch.Tensor, in_use: torch.Tensor | None = None, keep: torch.Tensor | None = None,
               hold: int = 1) -> torch.Tensor:
        """(N, d) the chosen skill per world, for states (N, S), features now and at the goal (N, F); worlds in
        ``keep`` (N,) bool keep the skill in use. ``hold``: the control steps the skill will be held before the next
        re-plan (``path_cost`` ``closest`` scores only where it can stop: :func:`stoppable_horizons`)."""
        stoppable = stoppable_horizons(self.model.horizons, hold, self.device)
        n = state.shape[0]
        fresh = sample_unit_sphere(self.num_candidates, self.skill_dim, self.device, self.generator)
        candidates = fresh.unsqueeze(0).expand(n, -1, -1)
        if in_use is not None:
            candidates = torch.cat([in_use.unsqueeze(1), candidates], dim=1)
        later = (sample_unit_sphere(self.later_candidates, self.skill_dim, self.device, self.generator)
                 if self.plan_depth == 2 else None)
        per_world = candidates.shape[1] * (self.later_candidates if later is not None else 1)
        chunk = max(1, _MAX_EVALUATIONS // per_world)  # worlds scored at once: bounded memory with many worlds
        settling = self._settling(current, goal, scale, angular)
        cost = torch.cat([self._costs(state[i: i + chunk], candidates[i: i + chunk], later, current[i: i + chunk],
                                      goal[i: i + chunk], scale, angular, stoppable,
                                      None if settling is None else settling[i: i + chunk])
                          for i in range(0, n, chunk)])
        best = cost.argmin(dim=1)
        if keep is not None and in_use is not None:
            best = torch.where(keep, torch.zeros_like(best), best)
        return candidates[torch.arange(n, device=state.device), best]

    def _settling(self, current: torch.Tensor, goal: torch.Tensor, scale: torch.Tensor,
                  angular: torch.Tensor) -> torch.Tensor | None:
        """(N,) bool, True where a world is scored by ``mean`` although ``path_cost`` is ``closest`` (it is within
        ``settle_within`` of its goal); None where every world is scored by ``path_cost``."""
        if self.path_cost == "mean" or self.settle_within <= 0:
            return None
        return goal_distances(current, goal, scale, angular) <= self.settle_within

    def _costs(self, state: torch.Tensor, candidates: torch.Tensor, later: torch.Tensor | None, current: torch.Tensor,
               goal: torch.Tensor, scale: torch.Tensor, angular: torch.Tensor, stoppable: torch.Tensor,
               settling: torch.Tensor | None = None) -> torch.Tensor:
        """(n, K) the cost of each world's candidates (pairs with ``later`` second skills when given); ``stoppable``
        (H,) the first skill's horizons that ``closest`` scores; ``settling`` (n,) bool the worlds scored by ``mean``
        instead."""
        n, k = candidates.shape[:2]
        predicted, reached_state = self.model(state.unsqueeze(1).expand(-1, k, -1), candidates)
        first = path_distances(predicted, current, goal, scale, angular)  # (n, K, H)
        pair = None
        if later is not None:
            k2 = later.shape[0]
            second, _ = self.model(reached_state.unsqueeze(2).expand(-1, -1, k2, -1),
                                   later.view(1, 1, k2, -1).expand(n, k, -1, -1))  # (n, K, K2, H, F)
            end = current.unsqueeze(1) + predicted[:, :, -1]  # (n, K, F) where the first skill ends
            pair = goal_distances(end[:, :, None, None, :] + second, goal[:, None, None, None, :], scale, angular)
        cost = self._reduce(first, pair, self.path_cost, stoppable)
        if settling is None:
            return cost
        return torch.where(settling.unsqueeze(1), self._reduce(first, pair, "mean", stoppable), cost)

    def _reduce(self, first: torch.Tensor, pair: torch.Tensor | None, how: str, stoppable: torch.Tensor
                ) -> torch.Tensor:
        """(n, K) the cost by ``how`` from the first skills' predicted distances to the goal (n, K, H) and, for pairs,
        the second skills' (n, K, K2, H): the best second skill per first one."""
        cost = reduce_path(first, self.weights, how, stoppable)
        if pair is None:
            return cost
        later_cost = reduce_path(pair, self.weights, how).min(dim=2).values
        if how == "closest":  # the pair's closest approach, by either skill
            return torch.minimum(cost, later_cost)
        return 0.5 * (cost + later_cost)
