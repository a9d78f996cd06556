"""The mirror maps (edubiped.rl.symmetry) are right physically, and the mirror-symmetry loss in PPO.

The maps are checked against the physics, not against a second copy of themselves: the env's own
observation of the mirror image of a state must be the mirrored observation of the state, and two
agents started in mirror states and driven by mirrored actions must stay mirror images.
"""
import numpy as np
import pytest
import torch
from click.testing import CliRunner

import physics
from edubiped import biped
from edubiped.cli import main
from edubiped.config import ConfigError, defaults, load_config
from edubiped.envs import BipedVecEnv
from edubiped.envs.observations import (OBSERVATION_SIZE, OBSERVATION_SLICES, POSE_SIZE, observation_workspace,
                                        observe_agent)
from edubiped.envs.toy import PointMassVecEnv
from edubiped.rl.metrics import read_metrics
from edubiped.rl.ppo import ActorCritic, PPOTrainer, RunningObsNormalizer, ppo_losses, ppo_update, symmetry_loss
from edubiped.rl.symmetry import (SymmetryMaps, action_mirror, joint_mirror, mirror, mirror_name, mirror_state,
                                  normalised_joint_signs, observation_mirror, symmetry_maps)

torch.set_num_threads(1)
MODEL = biped.build()
TREE = MODEL.tree
JOINT_Q = TREE.q_index[TREE.dof_body[TREE.actuated_dof]]


def random_state(rng):
    """A random configuration (pelvis anywhere, any orientation, joints within their limits) and velocity."""
    q = MODEL.neutral_configuration()
    q[:3] = rng.normal(size=3)
    quaternion = rng.normal(size=4)
    q[3:7] = quaternion / np.linalg.norm(quaternion)
    q[JOINT_Q] = rng.uniform(TREE.lower[TREE.actuated_dof], TREE.upper[TREE.actuated_dof])
    return q, 2.0 * rng.normal(size=TREE.nv)


def observe(env, q, v, body_contact, history, steps, target):
    """The env's observation of one agent in state (q, v) with this episode bookkeeping (no gait
    clock, facing +x as commanded, no turn): the observation code the env's kernels run
    (edubiped.envs.observations.observe_agent)."""
    out, pose = np.zeros(OBSERVATION_SIZE, np.float32), np.zeros(POSE_SIZE)
    observe_agent(TREE, observation_workspace(TREE, len(biped.BODY_NAMES)), q, v, body_contact, env._rules,
                   history, steps, 0.0, target, np.zeros(3), 0.0, out, pose)
    return out


# -- the maps ------------------------------------------------------------------------------------
def test_the_maps_are_their_own_inverse():
    for perm, sign in (observation_mirror(), action_mirror(), joint_mirror()):
        assert sorted(perm) == list(range(len(perm)))  # a permutation
        x = np.random.default_rng(0).normal(size=(5, len(perm)))
        np.testing.assert_array_equal(mirror(mirror(x, perm, sign), perm, sign), x)
        assert not np.array_equal(mirror(x, perm, sign), x)  # and not the identity
    q, v = random_state(np.random.default_rng(1))
    q2, v2 = mirror_state(*mirror_state(q, v))
    np.testing.assert_array_equal(q2, q)
    np.testing.assert_array_equal(v2, v)


def test_roll_and_yaw_flip_pitch_stays_left_and_right_swap():
    """The signs the model gives (symmetry.joint_mirror): every joint axis is x, y or z in the
    neutral pose, the same on both sides; a rotation mirrors to one about M a by minus the angle, so
    pitch (y, M y = −y) keeps its sign and roll (x) and yaw (z) flip it."""
    perm, sign = joint_mirror()
    names = MODEL.actuated_names
    for u, name in enumerate(names):
        assert names[perm[u]] == mirror_name(name)
        assert sign[u] == (1.0 if name.endswith("pitch") or name.startswith("knee") else -1.0), name
    # joint_rotation is normalised to the limits: the right roll limits are the left's mirrored
    # (model.py), so a left roll at +1 (upper) is the right roll at -1 (lower): the sign flips too,
    # as for the yaw and the waist roll (limits symmetric about 0); the action ranges likewise.
    rotation_sign = observation_mirror()[1][OBSERVATION_SLICES["joint_rotation"]]
    np.testing.assert_array_equal(rotation_sign, sign)
    np.testing.assert_array_equal(action_mirror()[1], sign)
    left, right = MODEL.dof_index("hip_left_roll"), MODEL.dof_index("hip_right_roll")
    assert (TREE.lower[right], TREE.upper[right]) == (-TREE.upper[left], -TREE.lower[left]) != \
        (TREE.lower[left], TREE.upper[left])


def test_limits_that_are_not_mirror_images_are_refused():
    # a right roll with the left's limits [-0.3, 0.6]: its mirror is no sign flip of the normalised angle
    with pytest.raises(ValueError, match="does not mirror"):
        normalised_joint_signs(np.array([-0.3, -0.3]), np.array([0.6, 0.6]), np.array([1, 0]), np.array([-1.0, -1.0]),
                               "joint")


# -- (b) the observation of the mirrored state ---------------------------------------------------------
def test_observation_of_the_mirror_state_is_the_mirrored_observation():
    env = BipedVecEnv(1, seed=0, autoreset=False)
    obs, _ = env.reset(seed=4)
    # the helper is the env's observation: the same numbers as the reset's
    np.testing.assert_array_equal(observe(env, env.scene.q[0], env.scene.v[0], env.scene.body_contact[0],
                                          env.state.history[0], env.state.steps[0], env.state.target[0]), obs[0])
    obs_perm, obs_sign = observation_mirror(env.model)
    body_perm = [MODEL.body_names.index(mirror_name(name)) for name in MODEL.body_names]
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, v = random_state(rng)
        contact = rng.random(TREE.n_bodies) < 0.5
        history = rng.normal(size=(env._rules.window + 1, 2))  # pelvis x, y at the last decisions
        q_mirror, v_mirror = mirror_state(q, v, env.model)
        contact_mirror = contact[body_perm]  # left and right bodies swap
        observed = observe(env, q, v, contact, history, 5, 1.3)
        observed_mirror = observe(env, q_mirror, v_mirror, contact_mirror, history * [1.0, -1.0], 5, 1.3)
        assert np.abs(observed).max() > 1.0  # a state far from the symmetric stance
        np.testing.assert_allclose(observed_mirror, mirror(observed, obs_perm, obs_sign), rtol=0, atol=1e-5)


# -- (c) dynamics --------------------------------------------------------------------------------
def mirrored_pair_error(action_sign=None, seed=0, decisions=50, action_scale=0.05):
    """Agent 0 starts as the env's reset puts it (feet on the ground, reset noise), agent 1 in its
    mirror image; they get random actions a and Ψa(a) for ``decisions`` decisions. Returns the
    largest |obs_1 − Ψo(obs_0)| over the run.

    The contact solver is made to converge (500 sweeps, tolerance 1e-12 N s): its projected
    Gauss-Seidel visits the left foot's contacts before the right's, so at the default 20 sweeps
    the two mirror images differ by the unconverged residual (≈ 1e-3..2e-2 after 50 decisions,
    measured), which the contacts then amplify; converged, what remains is ≈ 1e-4..4e-3."""
    env = BipedVecEnv(2, seed=0, autoreset=False)
    env.model.tree = env.model.tree._replace(solver_iterations=500, solver_tolerance=1e-12)
    obs_perm, obs_sign = observation_mirror(env.model)
    act_perm, act_sign = action_mirror(env.model)
    act_sign = act_sign if action_sign is None else action_sign
    env.reset(seed=seed)
    scene = env.scene
    physics.reset_copy(scene, 1, *mirror_state(scene.q[0], scene.v[0], env.model))
    env.set_target_velocity(env.state.target[0])
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(decisions):
        a = action_scale * rng.uniform(-1.0, 1.0, env.model.nu)
        obs, _, terminated, _, _ = env.step(np.stack([a, mirror(a, act_perm, act_sign)]))
        assert not terminated.any()
        worst = max(worst, float(np.abs(obs[1] - mirror(obs[0], obs_perm, obs_sign)).max()))
    return worst


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mirror_states_under_mirror_actions_stay_mirror_images(seed):
    assert mirrored_pair_error(seed=seed) < 1e-2


@pytest.mark.parametrize("joint", ["waist_roll", "hip_left_roll", "hip_left_yaw", "ankle_left_roll", "knee_left"])
def test_a_wrong_action_sign_breaks_the_mirror(joint):
    """The dynamics test can fail: one wrong sign in Ψa gives ≥ 0.1 (measured 0.1-0.5)."""
    sign = action_mirror()[1].copy()
    sign[MODEL.actuated_names.index(joint)] *= -1.0
    assert mirrored_pair_error(action_sign=sign, seed=0) > 5e-2


# -- the loss ------------------------------------------------------------------------------------
def asymmetric_model(seed=0):
    torch.manual_seed(seed)
    model = ActorCritic(OBSERVATION_SIZE, biped.N_ACTUATED, num_layers=1, hidden_units=32)
    torch.nn.init.normal_(model.actor_mean[-1].weight, std=0.3)  # not the near-zero initial head
    return model


def fixed_batch(n=64):
    env = BipedVecEnv(n, seed=0, autoreset=True)
    raw = [env.reset(seed=0)[0]]
    rng = np.random.default_rng(0)
    for _ in range(5):
        raw.append(env.step(rng.uniform(-0.5, 0.5, (n, env.model.nu)))[0])
    raw = torch.from_numpy(np.concatenate(raw))
    normalizer = RunningObsNormalizer(OBSERVATION_SIZE)
    normalizer.update(raw)
    maps = SymmetryMaps(env.model)
    return normalizer.normalize(raw), normalizer.normalize(maps.mirror_observations(raw)), maps


def test_symmetry_loss_is_the_squared_distance_summed_over_actions_averaged_over_states():
    obs, mirrored, maps = fixed_batch(8)
    model = asymmetric_model()
    perm, sign = maps.action("cpu")
    with torch.no_grad():
        mu, mu_mirror = model.actor_mean(obs).numpy(), model.actor_mean(mirrored).numpy()
        expected = np.mean(np.sum((mu - sign.numpy() * mu_mirror[:, perm.numpy()]) ** 2, axis=1))
        assert float(symmetry_loss(model, obs, mirrored, perm, sign)) == pytest.approx(expected, rel=1e-5)
        assert expected > 1e-3
        # a policy that is symmetric by construction, μ_sym(s) = ½(μ(s) + Ψa(μ(Ψo(s)))), has none
        symmetric = lambda o, o_m: 0.5 * (model.actor_mean(o) + sign * model.actor_mean(o_m)[:, perm])
        gap = symmetric(obs, mirrored) - sign * symmetric(mirrored, obs)[:, perm]
        assert float(gap.abs().max()) < 1e-6


def test_the_symmetry_loss_alone_makes_the_policy_symmetric():
    obs, mirrored, maps = fixed_batch()
    model = asymmetric_model()
    perm, sign = maps.action("cpu")
    optimizer = torch.optim.Adam(model.actor_mean.parameters(), lr=1e-3)
    start = symmetry_loss(model, obs, mirrored, perm, sign).item()
    for _ in range(30):
        loss = symmetry_loss(model, obs, mirrored, perm, sign)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert symmetry_loss(model, obs, mirrored, perm, sign).item() < 0.3 * start


def ppo_batch(obs, mirrored, n_actions, seed=0):
    g = torch.Generator().manual_seed(seed)
    n = obs.shape[0]
    return {"obs": obs, "mirrored_obs": mirrored, "actions": torch.randn(n, n_actions, generator=g),
            "log_probs": torch.randn(n, generator=g), "advantages": torch.randn(n, generator=g),
            "returns": torch.randn(n, generator=g), "values": torch.randn(n, generator=g)}


def test_ppo_update_with_weight_zero_is_unchanged_and_with_a_weight_reports_the_term():
    obs, mirrored, maps = fixed_batch(16)
    results = []
    for kwargs in ({}, {"symmetry_weight": 0.0, "action_mirror": maps.action("cpu")},
                   {"symmetry_weight": 4.0, "action_mirror": maps.action("cpu")}):
        model = asymmetric_model()
        optimizer = torch.optim.Adam(model.parameters(), lr=3e-4)
        stats = ppo_update(model, optimizer, ppo_batch(obs, mirrored, biped.N_ACTUATED), num_epoch=2, batch_size=32,
                           generator=torch.Generator().manual_seed(0), **kwargs)
        results.append((stats, [p.detach().clone() for p in model.parameters()]))
    (plain, plain_weights), (zero, zero_weights), (weighted, weighted_weights) = results
    assert plain == zero and "symmetry_loss" not in zero
    assert all(torch.equal(a, b) for a, b in zip(plain_weights, zero_weights))
    assert weighted["symmetry_loss"] > 0.0
    assert weighted["loss"] == pytest.approx(weighted["policy_loss"] + 0.5 * weighted["value_loss"]
                                             - 5e-3 * weighted["entropy"] + 4.0 * weighted["symmetry_loss"], rel=1e-4)
    assert not all(torch.equal(a, b) for a, b in zip(plain_weights, weighted_weights))


def test_the_update_runs_the_actor_once_per_minibatch_for_both_losses_with_the_same_gradient():
    """With the mirror loss, ppo_update runs the actor twice a minibatch (the observations, read by the
    PPO losses and the mirror loss alike, and the mirrored ones), not three times; the loss and its
    gradient are those of the two losses each running the actor itself."""
    obs, mirrored, maps = fixed_batch(64)
    perm, sign = maps.action("cpu")
    batch = ppo_batch(obs, mirrored, biped.N_ACTUATED)
    model = asymmetric_model()
    gradients = []
    for shared in (False, True):
        model.zero_grad()
        mean = model.actor_mean(obs) if shared else None
        terms = ppo_losses(model, obs, batch["actions"], batch["log_probs"], batch["advantages"], batch["returns"],
                           batch["values"], mean=mean)
        loss = terms["policy_loss"] + 4.0 * symmetry_loss(model, obs, mirrored, perm, sign, mean=mean)
        loss.backward()
        gradients.append((float(loss.detach()), [p.grad.clone() for p in model.parameters() if p.grad is not None]))
    (separate, separate_grads), (shared, shared_grads) = gradients
    assert shared == pytest.approx(separate, rel=1e-6)
    assert all(torch.allclose(a, b, rtol=1e-5, atol=1e-7) for a, b in zip(separate_grads, shared_grads))
    calls = []
    model.actor_mean.register_forward_hook(lambda module, inputs, output: calls.append(inputs[0].shape[0]))
    ppo_update(model, torch.optim.Adam(model.parameters(), lr=3e-4), batch, num_epoch=2, batch_size=32,
               generator=torch.Generator().manual_seed(0), symmetry_weight=4.0, action_mirror=(perm, sign))
    minibatches = obs.shape[0] // 32
    assert calls == [32] * (2 * minibatches * 2)  # 2 epochs x minibatches x (observations, mirrored ones)


# -- the configuration and the trainer -----------------------------------------------------------------
def test_the_key_is_off_by_default_and_checked():
    assert defaults()["ppo"]["symmetry_weight"] == 0.0
    assert load_config("paper")["ppo"]["symmetry_weight"] == 0.0
    assert load_config("walk", ["ppo.symmetry_weight=4"])["ppo"]["symmetry_weight"] == 4.0
    with pytest.raises(ConfigError) as info:
        load_config("walk", ["ppo.symmetry_weight=-1"])
    assert "\n" not in str(info.value) and "ppo.symmetry_weight" in str(info.value) and "≥ 0" in str(info.value)


def small_ppo(**overrides):
    ppo = dict(defaults()["ppo"], buffer_size=256, batch_size=64, num_layers=1, hidden_units=16)
    ppo.update(overrides)
    return ppo


def test_weight_zero_gives_the_numbers_of_a_run_without_the_key():
    def run(ppo):
        trainer = PPOTrainer(PointMassVecEnv(4, seed=3), ppo, seed=3)
        rows = [trainer.train_one_update() for _ in range(2)]
        return rows, trainer.model.state_dict()

    without = small_ppo()
    del without["symmetry_weight"]
    (rows_a, weights_a), (rows_b, weights_b) = run(without), run(small_ppo(symmetry_weight=0.0))
    for key in weights_a:
        assert torch.equal(weights_a[key], weights_b[key]), key
    numbers = lambda row: {k: v for k, v in row.items() if "second" not in k}  # all but the timings
    for a, b in zip(rows_a, rows_b):
        assert "symmetry_loss" not in b and numbers(a).keys() == numbers(b).keys()
        for key in numbers(a):  # equal, NaN (no episode ended) included
            assert a[key] == b[key] or (np.isnan(a[key]) and np.isnan(b[key])), key


def test_the_toy_env_has_no_mirror_image():
    env = PointMassVecEnv(2, seed=0)
    with pytest.raises(ConfigError, match="needs the biped") as info:
        symmetry_maps(env.single_observation_space.shape[0], env.single_action_space.shape[0])
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=r"needs the env's mirror maps: PPOTrainer\(\.\.\., mirror=\.\.\.\)"):
        PPOTrainer(env, small_ppo(symmetry_weight=4.0), seed=0)  # PPO knows no biped: the maps are handed in


def test_a_tiny_biped_training_logs_the_symmetry_loss(tmp_path):
    result = CliRunner().invoke(main, [
        "train", "walk", "--results-dir", str(tmp_path), "--run-id", "sym", "--max-steps", "128", "--num-agents", "4",
        "--set", "ppo.symmetry_weight=4", "--set", "ppo.buffer_size=64", "--set", "ppo.batch_size=32",
        "--set", "ppo.num_layers=1", "--set", "ppo.hidden_units=16", "--set", "run.torch_threads=1",
        "--set", "run.checkpoint_interval=128"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    rows = read_metrics(tmp_path / "sym")
    assert len(rows) == 2
    assert all(row["symmetry_loss"] > 0.0 for row in rows)
    assert "symmetry_weight = 4.0" in (tmp_path / "sym" / "config.toml").read_text()


def test_multi_skill_policies_use_the_term_too():
    from edubiped.rl import multiskill

    config = load_config("multiskill", ["env.num_agents=4", "ppo.buffer_size=128", "ppo.batch_size=64",
                                        "ppo.num_layers=1", "ppo.hidden_units=16", "run.threads=1",
                                        "curriculum.enabled=false", "ppo.symmetry_weight=4"])
    trainer = multiskill.make_multiskill_trainer(multiskill.make_multiskill_env(config, seed=0), config, seed=0)
    row = trainer.train_one_update()
    for name in trainer.names:
        assert row[f"{name}/symmetry_loss"] > 0.0, name
