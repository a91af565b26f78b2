"""SASD's parts: discriminator, reward, safety critic target, lambda, the Lagrangian gradient, skills."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from safe_skills.algorithms.lagrange import LagrangeMultiplier
from safe_skills.algorithms.safety_actor_term import SafetyActorTerm
from safe_skills.algorithms.safety_returns import cost_advantages, safety_lambda_returns
from safe_skills.config_utils import ConfigError, from_mapping
from safe_skills.algorithms.settings import LagrangeSettings, SASDSettings
from safe_skills.models import SafetyCritic, SkillDiscriminator
from safe_skills.models.discriminator import LSDDiscriminator
from safe_skills.skills import SkillSampler


def test_phi_is_1_lipschitz():
    torch.manual_seed(0)
    disc = LSDDiscriminator(12, 3)
    x = torch.randn(4096, 12)
    for _ in range(30):  # let the spectral-norm power iterations converge (train mode)
        disc(x)
    disc.eval()
    a, b = torch.randn(2000, 12) * 2.0, torch.randn(2000, 12) * 2.0
    with torch.no_grad():
        ratio = (disc(a) - disc(b)).norm(dim=-1) / (a - b).norm(dim=-1)
    assert ratio.max() <= 1.0 + 1e-2
    assert ratio.max() > 0.0  # not constant


def test_input_scale_sets_the_metric_phi_is_lipschitz_in():
    """phi of a scaled discriminator is phi of the scaled input: 1-Lipschitz in the metric ||scale * (s - s')||,
    so 0.1 m of box position scaled by 10 may move phi as far as 1 rad-sized change of the rotation entries."""
    torch.manual_seed(0)
    scale = [10.0, 10.0, 10.0] + [1.0] * 9
    scaled, plain = LSDDiscriminator(12, 3, [64, 64], input_scale=scale), LSDDiscriminator(12, 3, [64, 64])
    plain.load_state_dict({k: v for k, v in scaled.state_dict().items() if k != "input_scale"}, strict=False)
    x = torch.randn(512, 12)
    for _ in range(30):
        scaled(x), plain(x * torch.tensor(scale))
    scaled.eval(), plain.eval()
    with torch.no_grad():
        assert torch.allclose(scaled(x), plain(x * torch.tensor(scale)), atol=1e-5)
        a, b = torch.randn(2000, 12), torch.randn(2000, 12)
        ratio = (scaled(a) - scaled(b)).norm(dim=-1) / ((a - b) * torch.tensor(scale)).norm(dim=-1)
    assert ratio.max() <= 1.0 + 1e-2
    assert "input_scale" in scaled.state_dict() and scaled.state_dict()["input_scale"][0] == 10.0
    with pytest.raises(ValueError, match="input_scale has 2 values"):
        LSDDiscriminator(12, 3, input_scale=[1.0, 2.0])
    with pytest.raises(ConfigError, match="algo.discriminator.input_scale"):
        from_mapping(SASDSettings, {"discriminator": {"input_scale": [1.0, 0.0]}}, "algo")


def test_heading_input_turns_with_the_box_on_the_table_and_not_when_it_tips():
    """heading_scale appends (cos yaw, sin yaw) x scale to phi's scaled input: a turn on the table moves it, a roll
    about the box's x axis (the box tipped onto its side) does not, though it moves the rotation entries as far."""
    import math

    from safe_skills.rotations import yaw_rotation

    disc = SkillDiscriminator(12, 3, hidden_dims=[], input_scale=[10.0] * 3 + [1.0] * 9, heading_scale=3.0)
    assert disc.phi[0].in_features == 14 and float(disc.state_dict()["heading_scale"]) == 3.0
    disc.phi = torch.nn.Identity()  # expose the encoder's input
    c, s = math.cos(1.2), math.sin(1.2)
    roll = torch.tensor([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    turned = yaw_rotation(torch.tensor(0.8))
    poses = [torch.cat([torch.tensor([0.4, 0.1, 0.8]), r.flatten()]) for r in (torch.eye(3), turned, turned @ roll)]
    inputs = disc(torch.stack(poses))
    assert torch.allclose(inputs[:, :3], torch.tensor([4.0, 1.0, 8.0]).expand(3, 3))
    assert torch.allclose(inputs[0, 12:], torch.tensor([3.0, 0.0]), atol=1e-6)
    expected = 3.0 * torch.tensor([math.cos(0.8), math.sin(0.8)])
    assert torch.allclose(inputs[1, 12:], expected, atol=1e-6) and torch.allclose(inputs[2, 12:], expected, atol=1e-6)
    assert (inputs[2, 3:12] - inputs[1, 3:12]).norm() > 1.0  # the tip moves the rotation entries
    assert "heading_scale" not in SkillDiscriminator(12, 3).state_dict()  # off: checkpoints as before
    with pytest.raises(ValueError, match="heading_scale"):
        SkillDiscriminator(2, 2, heading_scale=1.0)  # the point mass has no heading
    with pytest.raises(ConfigError, match="algo.discriminator.heading_scale"):
        from_mapping(SASDSettings, {"discriminator": {"heading_scale": -1.0}}, "algo")


def test_frozen_skills_rebuild_phi_with_its_heading(tmp_path):
    """A checkpoint trained with the heading (here the runner of 2 worlds, untrained) comes back with the same phi:
    FrozenSkills builds the wider encoder from the saved heading_scale."""
    from hydra import compose, initialize_config_dir

    from safe_skills.commands.train import build_runner
    from safe_skills.paths import config_dir
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["+experiment=sasd_eps005", "env.num_envs=2", "device=cpu",
                                          "algo.discriminator.heading_scale=2.5"])
    runner = build_runner(cfg, tmp_path / "run")
    trained = runner.alg.discovery.discriminator
    path = runner.save_named("skills.pt")
    frozen = FrozenSkills(read_skill_checkpoint(path), "cpu")
    poses = torch.cat([torch.rand(5, 3), torch.linalg.qr(torch.randn(5, 3, 3))[0].flatten(1)], dim=-1)
    trained.eval()
    with torch.no_grad():
        assert torch.allclose(frozen.discriminator(poses), trained(poses), atol=1e-5)
    assert float(frozen.discriminator.heading_scale) == 2.5


@pytest.mark.parametrize("env, expected", [("ambidex_box", [10.0] * 3 + [1.0] * 9), ("pointmass", [1.0, 1.0])])
def test_default_input_scale_of_each_scene(tmp_path, env, expected):
    """The metric phi learns in, as the train command builds it: on AMBIDEX 10 cm of box travel weighs as 1 (the
    default since 2026-12-19, docs/results.md), on the point mass its x, y in m as they are."""
    from hydra import compose, initialize_config_dir

    from safe_skills.commands.train import build_runner
    from safe_skills.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[f"env={env}", "+experiment=sasd_eps005", "env.num_envs=2", "device=cpu"])
    runner = build_runner(cfg, tmp_path / "run")
    assert runner.alg.discovery.discriminator.input_scale.tolist() == expected


def test_reward_matches_hand_computation():
    disc = SkillDiscriminator(2, 2, hidden_dims=[])  # no spectral norm: phi(s) = W s + c
    with torch.no_grad():
        disc.phi[0].weight.copy_(torch.tensor([[1.0, 2.0], [0.0, -1.0]]))
        disc.phi[0].bias.copy_(torch.tensor([5.0, -3.0]))
    s = torch.tensor([[1.0, 1.0]])
    s_next = torch.tensor([[2.0, 0.0]])
    z = torch.tensor([[0.6, 0.8]])
    # phi(s') - phi(s) = W (s' - s) = [1*1 + 2*(-1), 0*1 + (-1)(-1)] = [-1, 1]; r = -0.6 + 0.8 = 0.2
    assert disc.reward(s, s_next, z).item() == pytest.approx(0.2, abs=1e-6)


def test_discriminator_training_raises_the_reward_along_z():
    torch.manual_seed(1)
    disc = LSDDiscriminator(12, 2, hidden_dims=[64, 64])
    opt = torch.optim.Adam(disc.parameters(), lr=1e-3)
    s = torch.randn(512, 12)
    z = torch.nn.functional.normalize(torch.randn(512, 2), dim=-1)
    s_next = s.clone()
    s_next[:, :2] += 0.1 * z  # the box moved along z
    before = disc.reward(s, s_next, z).mean().item()
    for _ in range(200):
        loss = disc.loss(s, s_next, z)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = disc.reward(s, s_next, z).mean().item()
    assert after > before + 0.03 and after <= 0.1 + 1e-2  # 1-Lipschitz caps it at |s' - s| = 0.1


def test_safety_critic_one_step_target_is_eq_4():
    """I(s) + (1 - I(s)) gamma Qbar(s', a'): an unsafe state is absorbing (1), an episode end bootstraps from s'
    (a truncation), an unsafe s' (a failure, or a fault, which SASD records as one) is worth 1."""
    gamma = 0.9
    q_next = torch.tensor([[0.5, 0.5, 0.5, 0.2]])
    unsafe = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    next_unsafe = torch.tensor([[1.0, 0.0, 0.0, 1.0]])
    dones = torch.tensor([[0.0, 0.0, 1.0, 1.0]])  # world 2 truncated at T, world 3 faulted
    target = safety_lambda_returns(unsafe, next_unsafe, dones, q_next, gamma, lam=0.0)
    assert target.squeeze(0).tolist() == pytest.approx([1.0, 0.45, 0.45, 0.9])


def test_safety_critic_output_is_tanh_bounded_and_target_is_delayed():
    critic = SafetyCritic(5, 2, hidden_dims=[16])
    s, a = torch.randn(64, 5) * 10, torch.randn(64, 2) * 10
    q = critic(s, a)
    assert q.shape == (64,) and (q.abs() <= 1).all()
    assert torch.allclose(critic.target_value(s, a), q.detach().clamp(min=0.0))  # a copy, clipped to [0, 1]
    with torch.no_grad():
        for p in critic.net.parameters():
            p.add_(0.5)
    critic.update_target(0.1)
    diff_target = (critic.target_value(s, a) - critic(s, a)).abs().max()
    assert diff_target > 1e-3  # the target moved only 10 % of the way


def test_lambda_rises_falls_and_stays_non_negative():
    lam = LagrangeMultiplier(epsilon=0.05, init=0.0, lr=0.5)
    values = [lam.update(0.3) for _ in range(3)]
    assert values[0] > 0 and values[1] > values[0] and values[2] > values[1]
    falling = [lam.update(0.0) for _ in range(50)]
    assert falling[0] < values[-1] and min(falling) == 0.0 and all(v >= 0.0 for v in falling)
    pid = LagrangeMultiplier(epsilon=0.05, pid=True)
    assert pid.update(0.5) > 0 and pid.update(0.5) > 0
    assert all(pid.update(0.0) >= 0.0 for _ in range(20))
    off = LagrangeMultiplier(epsilon=0.05, enabled=False, init=3.0)
    assert off.value == 0.0 and off.update(0.9) == 0.0
    for eps in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ConfigError, match="algo.epsilon"):
            SASDSettings(epsilon=eps)


def test_relative_dual_error_rises_and_falls_at_one_rate():
    absolute = LagrangeMultiplier(epsilon=0.05, init=2.0, lr=0.5)
    assert absolute.update(0.95) == pytest.approx(2.45) and absolute.update(0.0) == pytest.approx(2.425)  # 18:1
    relative = LagrangeMultiplier(epsilon=0.05, init=2.0, lr=0.1, error="relative")
    assert relative.update(0.95) == pytest.approx(2.1)  # (0.95 - 0.05) / 0.05 = 18, clipped to 1
    assert relative.update(0.0) == pytest.approx(2.0)   # -1: as fast down as up
    assert relative.update(0.075) == pytest.approx(2.05)  # +0.5 inside the clip
    assert relative.update(0.05) == pytest.approx(2.05)   # at epsilon lambda stays
    pid = LagrangeMultiplier(epsilon=0.01, pid=True, kp=1.0, ki=0.0, error="relative")
    assert pid.update(0.015) == pytest.approx(0.5)       # kp * (0.015 - 0.01) / 0.01
    with pytest.raises(ValueError, match="error"):
        LagrangeMultiplier(epsilon=0.05, error="ratio")
    with pytest.raises(ConfigError, match="algo.lagrange.error"):
        LagrangeSettings(error="ratio")


def test_lagrangian_gradient_reaches_the_actor_and_lowers_q_safe():
    from rsl_rl.models import MLPModel

    torch.manual_seed(0)
    obs = TensorDict({"policy": torch.randn(256, 6), "state": torch.randn(256, 4)}, batch_size=[256])
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 2, hidden_dims=[32], activation="elu",
                     distribution_cfg={"class_name": "GaussianDistribution", "init_std": 0.3})
    critic = SafetyCritic(4, 2, hidden_dims=[])  # toy critic: Q = tanh(w . [s, a]), rising with a_0
    with torch.no_grad():
        critic.net[0].weight.copy_(torch.tensor([[0.0, 0.0, 0.0, 0.0, 1.0, 0.0]]))
        critic.net[0].bias.zero_()
    for p in critic.parameters():
        p.requires_grad_(False)
    term = SafetyActorTerm(critic, active=True, actor_term="q")
    term.weight = 1.0  # lambda (over 1 + lambda), set by SASD every update
    batch = type("Batch", (), {"observations": obs})()
    optimizer = torch.optim.SGD(actor.parameters(), lr=0.5)

    def q_of_mean():
        with torch.no_grad():
            actor(obs, stochastic_output=True)
            return critic(obs["state"], actor.output_mean).mean().item()

    before = q_of_mean()
    for step in range(30):
        actor(obs, stochastic_output=True)
        loss = term.compute_loss(actor, batch, 256)
        optimizer.zero_grad()
        loss.backward()
        if step == 0:
            grads = [p.grad for p in actor.parameters() if p.grad is not None]
            assert grads and sum(g.abs().sum().item() for g in grads) > 0.0
        optimizer.step()
    assert q_of_mean() < before - 0.1


def test_skill_sampler_unit_norm_switch_every_n_and_fresh_draw_at_reset():
    sampler = SkillSampler(num_envs=5, skill_dim=3, steps_per_skill=4, horizon=300, device="cpu", seed=0)
    assert torch.allclose(sampler.skills.norm(dim=-1), torch.ones(5))
    no_done = torch.zeros(5, dtype=torch.bool)
    history = [sampler.skills.clone()]
    switches = []
    for _ in range(12):
        switches.append(sampler.step(no_done).clone())
        history.append(sampler.skills.clone())
        assert torch.allclose(sampler.skills.norm(dim=-1), torch.ones(5), atol=1e-6)
    # a switch exactly every 4 steps, for every world
    assert [bool(s.all()) for s in switches] == [i % 4 == 3 for i in range(12)]
    assert all(not s.any() for i, s in enumerate(switches) if i % 4 != 3)
    for i in range(12):
        changed = ~torch.isclose(history[i + 1], history[i]).all(dim=-1)
        assert torch.equal(changed, switches[i])
    done = torch.tensor([True, False, False, False, True])
    before = sampler.skills.clone()
    switched = sampler.step(done)
    assert switched.tolist() == done.tolist()
    assert not torch.allclose(sampler.skills[0], before[0]) and torch.equal(sampler.skills[1], before[1])
    assert sampler.steps_held.tolist() == [0, 1, 1, 1, 0]


def test_skill_sampler_holds_each_skill_a_random_number_of_steps_in_the_range():
    """skill.min_steps_per_skill = 2 with n = 5: every skill is held between 2 and 5 steps, each length occurs, the
    switch comes exactly when a world's drawn hold is over; a checkpointed state restores the holds."""
    sampler = SkillSampler(num_envs=64, skill_dim=3, steps_per_skill=5, horizon=300, device="cpu", seed=1,
                           min_steps_per_skill=2)
    no_done = torch.zeros(64, dtype=torch.bool)
    held = torch.zeros(64, dtype=torch.long)
    lengths = []
    for _ in range(60):
        expected = sampler.steps_held + 1 >= sampler.hold_for
        switch = sampler.step(no_done)
        assert torch.equal(switch, expected)
        held += 1
        lengths += held[switch].tolist()
        held[switch] = 0
    assert set(lengths) == {2, 3, 4, 5}
    state = sampler.state_dict()
    other = SkillSampler(num_envs=64, skill_dim=3, steps_per_skill=5, horizon=300, device="cpu", seed=9,
                         min_steps_per_skill=2)
    other.load_state_dict(state)
    assert torch.equal(other.hold_for, sampler.hold_for) and torch.equal(other.skills, sampler.skills)
    old = {k: v for k, v in state.items() if k != "hold_for"}  # a checkpoint from before the key: n for everyone
    other.load_state_dict(old)
    assert other.hold_for.eq(5).all()
    # a resume that changed the holds: fixed n holds for n, a narrower range clamps into it
    fixed = SkillSampler(num_envs=64, skill_dim=3, steps_per_skill=5, horizon=300, device="cpu", seed=9)
    fixed.load_state_dict(state)
    assert fixed.hold_for.eq(5).all()
    narrow = SkillSampler(num_envs=64, skill_dim=3, steps_per_skill=4, horizon=300, device="cpu", seed=9,
                          min_steps_per_skill=3)
    narrow.load_state_dict(state)
    assert bool(((narrow.hold_for >= 3) & (narrow.hold_for <= 4)).all())


@pytest.mark.parametrize("low", [0, 6, 2.5, True])
def test_skill_sampler_rejects_a_min_hold_outside_1_to_n(low):
    with pytest.raises(ConfigError, match="skill.min_steps_per_skill"):
        SkillSampler(num_envs=2, skill_dim=3, steps_per_skill=5, horizon=300, device="cpu", min_steps_per_skill=low)


@pytest.mark.parametrize("n", [0, 301])
def test_skill_sampler_rejects_n_outside_1_to_T(n):
    with pytest.raises(ConfigError, match="skill.steps_per_skill"):
        SkillSampler(num_envs=2, skill_dim=3, steps_per_skill=n, horizon=300, device="cpu")


def test_storage_keeps_the_observation_that_chose_the_action(tmp_path):
    """rsl-rl-lib stores act()'s observation after env.step: the env must not overwrite it in place."""
    from hydra import compose, initialize_config_dir

    from safe_skills.commands.train import build_runner
    from safe_skills.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["+experiment=sasd_eps005", "env.num_envs=4", "device=cpu",
                                          "train.num_steps_per_env=4", "skill.steps_per_skill=1"])
    runner = build_runner(cfg, tmp_path / "run")
    env, alg = runner.env, runner.alg
    obs = env.get_observations()
    with torch.inference_mode():
        for t in range(3):  # the runner's rollout loop
            before = {k: obs[k].clone() for k in ("policy", "state", "box_pose", "discovery", "skill")}
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
            for key, value in before.items():
                assert torch.equal(alg.storage.observations[key][t], value), (t, key)
            # the skill changes every step here (n = 1), and s_{t+1} differs from s_t
            assert not torch.equal(alg.storage.observations["skill"][t], obs["skill"])
            assert not torch.equal(alg.storage.observations["discovery"][t], alg.extras.next_discovery[t])


def test_logit_actor_term_keeps_a_gradient_where_q_safe_saturates():
    """With Q_safe ~ 1 everywhere, Eq. 10's term gives the actor almost no gradient; the logit term does."""
    from rsl_rl.models import MLPModel

    torch.manual_seed(0)
    obs = TensorDict({"policy": torch.randn(64, 6), "state": torch.randn(64, 4)}, batch_size=[64])
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 2, hidden_dims=[32], activation="elu",
                     distribution_cfg={"class_name": "GaussianDistribution", "init_std": 0.3})
    critic = SafetyCritic(4, 2, hidden_dims=[])
    with torch.no_grad():  # u = 8 + a_0: Q_safe = tanh(u) > 0.9999 for every action in [-1, 1]
        critic.net[0].weight.copy_(torch.tensor([[0.0, 0.0, 0.0, 0.0, 1.0, 0.0]]))
        critic.net[0].bias.fill_(8.0)
    for p in critic.parameters():
        p.requires_grad_(False)
    batch = type("Batch", (), {"observations": obs})()
    norms = {}
    for actor_term in ("q", "logit"):
        term = SafetyActorTerm(critic, True, actor_term)
        term.weight = 1.0
        actor.zero_grad()
        torch.manual_seed(1)
        actor(obs, stochastic_output=True)
        term.compute_loss(actor, batch, 64).backward()
        norms[actor_term] = sum(p.grad.abs().sum().item() for p in actor.parameters() if p.grad is not None)
    assert norms["logit"] > 1e3 * norms["q"] > 0.0
    with pytest.raises(ValueError, match="critic actor term"):
        SafetyActorTerm(critic, True, "tanh")



def test_bound_loss_pulls_a_policy_mean_back_inside_the_action_range_even_without_safety():
    from rsl_rl.models import MLPModel

    torch.manual_seed(0)
    obs = TensorDict({"policy": torch.randn(64, 6), "state": torch.randn(64, 4)}, batch_size=[64])
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 2, hidden_dims=[32], activation="elu",
                     distribution_cfg={"class_name": "GaussianDistribution", "init_std": 0.3})
    with torch.no_grad():
        actor.mlp[-1].bias.copy_(torch.tensor([3.0, -0.2]))  # first action's mean far beyond the bound
    critic = SafetyCritic(4, 2, hidden_dims=[8])
    term = SafetyActorTerm(critic, False, "logit", bound_coef=1.0)
    batch = type("Batch", (), {"observations": obs})()
    optimizer = torch.optim.SGD(actor.parameters(), lr=0.05)
    for _ in range(200):
        actor(obs, stochastic_output=True)
        loss = term.compute_loss(actor, batch, 64)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert term.pop_bound_loss() > 0.0 and term.pop_bound_loss() == 0.0  # averaged, then reset
    with torch.no_grad():
        actor(obs, stochastic_output=True)
        assert actor.output_mean.abs().max().item() < 1.1
    with pytest.raises(ValueError, match="action_bound_coef"):
        SafetyActorTerm(critic, True, "logit", bound_coef=-1.0)


def test_safety_lambda_returns_match_hand_computed_values():
    """One world: safe for 3 steps, then s_4 (the state after step 3) is unsafe and stays unsafe."""
    gamma = 0.9
    unsafe = torch.tensor([0.0, 0.0, 0.0, 1.0, 1.0]).unsqueeze(-1)
    next_unsafe = torch.tensor([0.0, 0.0, 1.0, 1.0, 1.0]).unsqueeze(-1)
    dones = torch.zeros(5, 1)
    next_values = torch.full((5, 1), 0.5)
    one_step = safety_lambda_returns(unsafe, next_unsafe, dones, next_values, gamma, 0.0).squeeze(-1)
    # Eq. 4: I(s) + (1 - I(s)) gamma Q(s'), with Q(s') = 1 for an unsafe s'
    assert one_step.tolist() == pytest.approx([0.45, 0.45, 0.9, 1.0, 1.0])
    monte_carlo = safety_lambda_returns(unsafe, next_unsafe, dones, next_values, gamma, 1.0).squeeze(-1)
    assert monte_carlo.tolist() == pytest.approx([0.729, 0.81, 0.9, 1.0, 1.0])  # gamma^k to the first failure
    # an episode end bootstraps from the critic's value of s_{t+1}, not from the next stored (reset) state
    dones[1] = 1.0
    cut = safety_lambda_returns(unsafe, next_unsafe, dones, next_values, gamma, 1.0).squeeze(-1)
    assert cut[:2].tolist() == pytest.approx([0.9 * 0.45, 0.9 * 0.5])
    advantages = cost_advantages(monte_carlo.unsqueeze(-1), torch.full((5, 1), 0.5), unsafe).squeeze(-1)
    assert advantages[:3].tolist() == pytest.approx([0.229, 0.31, 0.4]) and advantages[3:].tolist() == [0.0, 0.0]


def test_target_values_are_clipped_to_probabilities():
    critic = SafetyCritic(3, 1, hidden_dims=[])
    with torch.no_grad():
        critic.target[0].weight.zero_()
        critic.target[0].bias.fill_(-2.0)  # tanh(-2) < 0: not a probability
    assert critic.target_value(torch.zeros(4, 3), torch.zeros(4, 1)).tolist() == [0.0] * 4


def test_beta_policy_starts_at_mean_zero_with_the_chosen_std_and_stays_bounded():
    from rsl_rl.models import MLPModel

    obs = TensorDict({"policy": torch.randn(4096, 6) * 3}, batch_size=[4096])
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 2, hidden_dims=[32], activation="elu",
                     distribution_cfg={"class_name": "safe_skills.models.distributions:BetaPolicyDistribution",
                                       "init_std": 0.25})
    samples = actor(obs, stochastic_output=True)
    assert samples.abs().max() <= 1.0
    assert actor(obs).abs().max() < 1e-6  # the mean action is 0 in every state
    assert samples.std(0).tolist() == pytest.approx([0.25, 0.25], abs=0.01)
    with pytest.raises(ValueError, match="policy.init_std"):
        MLPModel(obs, {"actor": ["policy"]}, "actor", 2, hidden_dims=[8], distribution_cfg={
            "class_name": "safe_skills.models.distributions:BetaPolicyDistribution", "init_std": 1.5})


def test_noise_schedule_raises_the_concentrations_linearly_and_keeps_the_mean():
    """policy.noise_schedule: k(i) = 1 + (final - 1) min(i / iterations, 1) times both Beta concentrations; the mean
    action is unchanged and the std falls by about sqrt(k) (exactly so for a Beta whose concentrations are large)."""
    from rsl_rl.models import MLPModel

    obs = TensorDict({"policy": torch.randn(8192, 6)}, batch_size=[8192])
    cfg = {"class_name": "safe_skills.models.distributions:BetaPolicyDistribution", "init_std": 0.25,
           "final_scale": 4.0, "schedule_iterations": 10}
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 2, hidden_dims=[32], activation="elu", distribution_cfg=cfg)
    dist = actor.distribution
    assert [dist.set_progress(i) for i in (0, 5, 10, 50)] == [1.0, 2.5, 4.0, 4.0]
    torch.manual_seed(0)
    stds, means = [], []
    for i in (0, 10):
        dist.set_progress(i)
        samples = actor(obs, stochastic_output=True)
        stds.append(samples.std(0))
        means.append(samples.mean(0))
        assert float(dist.std.detach().mean()) == pytest.approx(float(samples.std(0).mean()), rel=0.05)
    assert torch.allclose(means[0], means[1], atol=0.01)
    ratio = (stds[1] / stds[0]).tolist()
    assert all(1 / 2.0 - 0.03 < r < 1 / 2.0 + 0.06 for r in ratio), ratio  # c = 7.5 -> 30: std 0.25 -> 0.127
    for bad, key in (({"final_scale": 0.5}, "final_scale"), ({"final_scale": float("nan")}, "final_scale"),
                     ({"schedule_iterations": 0}, "noise_schedule.iterations")):
        with pytest.raises(ValueError, match=key):
            MLPModel(obs, {"actor": ["policy"]}, "actor", 2, hidden_dims=[8], distribution_cfg={**cfg, **bad})


@pytest.mark.parametrize("constraint_on", ["sampled", "mean"])
def test_dual_step_reads_the_chosen_actions_and_entropy_bonus_follows_lambda(tmp_path, constraint_on):
    """lagrange.constraint_on picks the actions E[Q_safe] is taken over; normalize_entropy divides PPO's entropy
    bonus by 1 + lambda after each dual step (testbed physics, a real update)."""
    from hydra import compose, initialize_config_dir

    from safe_skills.commands.train import build_runner
    from safe_skills.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["env=pointmass", "+experiment=sasd_eps005", "env.num_envs=16", "device=cpu",
                                          "train.num_steps_per_env=8", f"algo.lagrange.constraint_on={constraint_on}",
                                          "algo.lagrange.normalize_entropy=true", "algo.lagrange.init=3.0"])
    runner = build_runner(cfg, tmp_path / "run")
    alg = runner.alg
    base = alg.entropy_coef
    obs = runner.env.get_observations()
    with torch.inference_mode():
        for _ in range(8):
            actions = alg.act(obs)
            obs, rewards, dones, extras = runner.env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
        alg.compute_returns(obs)
    s = alg.storage
    with torch.no_grad():
        state = s.observations["state"]
        on_samples = alg.safety.critic(state, s.actions).mean().item()
        on_means = alg.safety.critic(state, alg.actor(s.observations)).mean().item()
    assert on_samples != on_means  # the two choices are different numbers
    assert alg.safety.mean_q(s, alg.actor) == pytest.approx(on_samples if constraint_on == "sampled" else on_means)
    alg.update()
    lam = alg.iteration_stats["SASD/lambda"]
    assert lam > 0
    assert alg.entropy_coef == pytest.approx(base / (1.0 + lam))
