"""PPO pieces against hand computations, and PPO as a whole against the toy task."""
import math

import numpy as np
import torch

from edubiped.rl.checkpoints import load_checkpoint, save_checkpoint
from edubiped.config import defaults
from edubiped.rl.ppo import (ActorCritic, Learner, PPOTrainer, RunningObsNormalizer, collect_rollout, compute_gae,
                          ppo_losses, ppo_update)
from edubiped.envs.toy import PointMassVecEnv
from edubiped.rl import ppo

torch.set_num_threads(1)

TIMING_KEYS = {"rollout_seconds", "update_seconds", "steps_per_second", "wall_seconds"}


def small_ppo(**changes):
    ppo = defaults()["ppo"]
    ppo.update(buffer_size=1024, batch_size=256, num_epoch=4, num_layers=2, hidden_units=64,
               max_steps=100_000, learning_rate=1e-3, gamma=0.99)
    ppo.update(changes)
    return ppo


def rows_without_timing(rows):
    """Rows comparable with ==: timings dropped, NaN (never equal to itself) spelled "nan"."""
    def same(v):
        return "nan" if isinstance(v, float) and math.isnan(v) else v
    return [{k: same(v) for k, v in row.items() if k not in TIMING_KEYS} for row in rows]


# -- GAE --------------------------------------------------------------------------------------------
def test_gae_matches_hand_computation_with_termination_and_truncation():
    g, lam = 0.9, 0.8
    # One agent, four steps: step 1 terminates, step 3 is truncated (next value = V(final_obs) = 5).
    rewards = torch.tensor([[1.0], [2.0], [3.0], [4.0]])
    values = torch.tensor([[0.5], [1.0], [1.5], [2.0]])
    next_values = torch.tensor([[1.0], [99.0], [2.0], [5.0]])  # 99: the reset obs, must be ignored
    terminated = torch.tensor([[False], [True], [False], [False]])
    segment_ends = torch.tensor([[False], [True], [False], [True]])
    adv, ret = compute_gae(rewards, values, next_values, terminated, segment_ends, g, lam)

    d3 = 4.0 + g * 5.0 - 2.0  # truncated: bootstraps from V(final_obs)
    d2 = 3.0 + g * 2.0 - 1.5
    d1 = 2.0 - 1.0  # terminated: no bootstrap
    d0 = 1.0 + g * 1.0 - 0.5
    a3 = d3
    a2 = d2 + g * lam * a3
    a1 = d1  # recursion cut at the episode end
    a0 = d0 + g * lam * a1
    expected = torch.tensor([[a0], [a1], [a2], [a3]])
    assert torch.allclose(adv, expected, atol=1e-6)
    assert torch.allclose(ret, expected + values, atol=1e-6)


def test_gae_with_lambda_one_is_discounted_return_minus_value():
    rewards = torch.ones(5, 2)
    values = torch.zeros(5, 2)
    terminated = torch.zeros(5, 2, dtype=torch.bool)
    terminated[-1] = True
    adv, _ = compute_gae(rewards, values, torch.zeros(5, 2), terminated, terminated.clone(), 0.5, 1.0)
    expected = torch.tensor([sum(0.5**k for k in range(5 - t)) for t in range(5)])
    assert torch.allclose(adv[:, 0], expected) and torch.allclose(adv[:, 1], expected)


# -- losses and update ------------------------------------------------------------------------------
def make_batch(model, n=64, seed=0):
    gen = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 4, generator=gen)
    with torch.no_grad():
        dist = model.distribution(obs)
        actions = dist.sample()
        log_probs = dist.log_prob(actions).sum(-1)
        values = model.value(obs)
    advantages = torch.randn(n, generator=gen)
    return {"obs": obs, "actions": actions, "log_probs": log_probs, "advantages": advantages,
            "returns": values + advantages, "values": values}


def test_losses_at_the_old_policy():
    torch.manual_seed(0)
    model = ActorCritic(4, 2, num_layers=1, hidden_units=16)
    b = make_batch(model)
    terms = ppo_losses(model, b["obs"], b["actions"], b["log_probs"], b["advantages"], b["returns"], b["values"])
    terms = {k: v.detach() for k, v in terms.items()}
    # ratio = 1 and advantages normalised to mean 0: the surrogate is 0, nothing is clipped, KL is 0
    assert abs(float(terms["policy_loss"])) < 1e-6
    assert float(terms["clip_fraction"]) == 0.0
    assert abs(float(terms["approx_kl"])) < 1e-7
    assert math.isclose(float(terms["value_loss"]), 0.5 * float((b["advantages"] ** 2).mean()), rel_tol=1e-5)
    # entropy of N(0, 1) per dimension is 0.5 log(2πe); log_std starts at 0
    assert math.isclose(float(terms["entropy"]), 2 * 0.5 * math.log(2 * math.pi * math.e), rel_tol=1e-5)


def test_clipped_surrogate_has_no_gradient_beyond_the_clip():
    torch.manual_seed(0)
    model = ActorCritic(4, 2, num_layers=1, hidden_units=16)
    b = make_batch(model, n=8)
    # Pretend the old policy gave these actions much lower probability: ratio ≫ 1 + ε
    old = b["log_probs"] - 1.0
    adv = torch.ones(8)  # positive advantage: the clipped branch is the min, so no gradient
    terms = ppo_losses(model, b["obs"], b["actions"], old, adv, b["returns"], b["values"],
                       normalize_advantage=False)
    assert float(terms["clip_fraction"]) == 1.0
    terms["policy_loss"].backward()
    assert all(p.grad is None or float(p.grad.abs().max()) == 0.0 for p in model.actor_mean.parameters())


def test_update_moves_toward_advantage_and_nan_keeps_good_weights():
    torch.manual_seed(0)
    model = ActorCritic(4, 2, num_layers=1, hidden_units=16)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3, eps=1e-5)
    b = make_batch(model)
    stats = ppo_update(model, optimizer, b, num_epoch=2, batch_size=16, generator=torch.Generator().manual_seed(0))
    assert stats["nan_stopped"] == 0.0 and stats["approx_kl"] > 0
    before = {k: v.clone() for k, v in model.state_dict().items()}
    b["advantages"][:] = float("nan")  # every minibatch's loss is NaN: the very first one must stop
    stats = ppo_update(model, optimizer, b, num_epoch=2, batch_size=16, generator=torch.Generator().manual_seed(0))
    assert stats["nan_stopped"] == 1.0
    for k, v in model.state_dict().items():
        assert torch.equal(v, before[k]), f"{k} changed by a NaN update"
    b["advantages"][:] = 1.0
    stats = ppo_update(model, optimizer, b, num_epoch=1, batch_size=16)
    assert stats["nan_stopped"] == 0.0  # the optimiser is still usable


def test_a_last_minibatch_of_one_sample_joins_the_one_before():
    """A policy's steps in a multi-skill round are any number: with 2 x 32 + 1 of them the last
    minibatch would hold one sample, whose advantage has no standard deviation (NaN): it is updated
    with the minibatch before it instead, and the update runs to its end."""
    torch.manual_seed(0)
    model = ActorCritic(4, 2, num_layers=1, hidden_units=8)
    g = torch.Generator().manual_seed(0)
    n = 2 * 32 + 1
    batch = {"obs": torch.randn(n, 4, generator=g), "actions": torch.randn(n, 2, generator=g),
             "log_probs": torch.randn(n, generator=g), "advantages": torch.randn(n, generator=g),
             "returns": torch.randn(n, generator=g), "values": torch.randn(n, generator=g)}
    sizes = []
    model.critic.register_forward_hook(lambda module, inputs, output: sizes.append(inputs[0].shape[0]))
    stats = ppo_update(model, torch.optim.Adam(model.parameters(), lr=3e-4), batch, num_epoch=2, batch_size=32,
                       generator=torch.Generator().manual_seed(0))
    assert stats["nan_stopped"] == 0.0 and all(math.isfinite(v) for v in stats.values())
    assert sizes == [32, 33] * 2


def test_normalizer_matches_numpy():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, (1000, 3)).astype(np.float32)
    norm = RunningObsNormalizer(3)
    for chunk in np.split(data, 10):
        norm.update(torch.from_numpy(chunk))
    assert np.allclose(norm.mean.numpy(), data.mean(0), atol=1e-3)
    assert np.allclose(norm.var.numpy(), data.var(0), rtol=1e-3)
    out = norm.normalize(torch.full((1, 3), 1e6))
    assert float(out.max()) == 10.0  # clipped


# -- rollout ----------------------------------------------------------------------------------------
class RecordingEnv(PointMassVecEnv):
    """The toy env, remembering each step's info."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.infos = []

    def step(self, actions):
        out = super().step(actions)
        self.infos.append(out[4])
        return out


def test_rollout_bootstraps_truncation_from_final_obs():
    from edubiped.rl.ppo import RolloutState

    env = RecordingEnv(3, config={"max_episode_steps": 4}, seed=0)
    torch.manual_seed(0)
    policy = Learner("policy", 4, 2, small_ppo(num_layers=1, hidden_units=16, normalize=False))
    model = policy.model
    obs, _ = env.reset(seed=0)
    state = RolloutState(obs, 3)
    r = collect_rollout(env, [policy], state, 10, time_horizon=1000, generator=torch.Generator().manual_seed(0))
    info = env.infos[3]  # step index 3: every agent hits the 4-step limit (unless it left the arena)
    truncated = info["_final_obs"] & ~info["fell"]
    assert truncated.any()
    with torch.no_grad():
        v_final = model.value(torch.from_numpy(info["final_obs"]))
    assert torch.allclose(r["next_values"][3][truncated], v_final[truncated], atol=1e-5)
    assert bool(r["segment_ends"][3][truncated].all())
    # a step inside an episode bootstraps from the next stored observation's value
    assert torch.allclose(r["next_values"][1], r["values"][2])
    assert bool(r["segment_ends"][-1].all())


def test_time_horizon_cuts_segments():
    from edubiped.rl.ppo import RolloutState

    env = PointMassVecEnv(2, config={"max_episode_steps": 1000, "arena_radius": 1e9}, seed=0)
    policy = Learner("policy", 4, 2, small_ppo(num_layers=1, hidden_units=8))
    obs, _ = env.reset(seed=0)
    r = collect_rollout(env, [policy], RolloutState(obs, 2), 10, time_horizon=4,
                        generator=torch.Generator().manual_seed(0))
    ends = r["segment_ends"][:, 0].tolist()
    assert ends == [False, False, False, True, False, False, False, True, False, True]
    assert not bool(r["terminated"].any())


# -- whole algorithm --------------------------------------------------------------------------------
def test_ppo_learns_the_toy_task():
    env = PointMassVecEnv(16, seed=0)
    trainer = PPOTrainer(env, small_ppo(buffer_size=2048, max_steps=40_960), seed=0)
    rows = []
    while not trainer.done():
        rows.append(trainer.train_one_update())
    first, last = rows[0]["mean_return"], rows[-1]["mean_return"]
    # a random policy gets ≈ 6 (it drifts; the target pays exp(−2·distance)); staying on target ≈ 85
    assert first < 15
    assert last > 50, f"PPO did not learn: return {first:.1f} -> {last:.1f}"


def test_a_linear_sigma_schedule_sets_the_noise_and_is_not_trained():
    ppo = small_ppo(buffer_size=256, batch_size=64, max_steps=1024, init_log_std=-1.0,
                    log_std_schedule="linear", final_log_std=-2.0)
    trainer = PPOTrainer(PointMassVecEnv(4, seed=0), ppo, seed=0)
    seen = []
    while not trainer.done():
        row = trainer.train_one_update()
        seen.append(float(trainer.model.log_std[0]))  # what the update just rolled out with
        assert math.isclose(row["action_std"], math.exp(seen[-1]), rel_tol=1e-6)  # the update left it
    assert np.allclose(seen, [-1.0, -1.25, -1.5, -1.75])  # l0 + (l1 - l0) n / N at n = 0, 256, 512, 768
    assert not trainer.model.log_std.requires_grad

    learned = PPOTrainer(PointMassVecEnv(4, seed=0), small_ppo(buffer_size=256, batch_size=64,
                                                               init_log_std=-1.0), seed=0)
    learned.train_one_update()
    assert float(learned.model.log_std.detach()[0]) != -1.0  # the default: σ a trained parameter


def test_a_learning_rate_warmup_grows_the_first_rounds_learning_rate_to_its_schedule():
    """lr = lr0 (1 - n / N) min(1, (n + B) / W): the rounds' learning rates, logged in metrics, at
    n = 0, 256, ... with B = 256 and W = 768 grow over three rounds, then follow the linear decay;
    without a warm-up (the default) the first round has all of it."""
    ppo = small_ppo(buffer_size=256, batch_size=64, max_steps=1536, learning_rate=1e-3, learning_rate_warmup=768)
    trainer = PPOTrainer(PointMassVecEnv(4, seed=0), ppo, seed=0)
    rates = []
    while not trainer.done():
        rates.append(trainer.train_one_update()["learning_rate"])
    decay = [1 - n / 1536 for n in range(0, 1536, 256)]
    assert np.allclose(rates, [1e-3 * d * min(1, (n + 1) / 3) for n, d in enumerate(decay)])
    plain = PPOTrainer(PointMassVecEnv(4, seed=0), small_ppo(buffer_size=256, batch_size=64), seed=0)
    assert plain.train_one_update()["learning_rate"] == 1e-3


def test_same_seed_same_numbers():
    """Two trainings in this process, on this machine: equal on any CPU (never compared with numbers
    recorded on another CPU)."""

    def run():
        trainer = PPOTrainer(PointMassVecEnv(4, seed=3), small_ppo(buffer_size=256, batch_size=64), seed=3)
        return rows_without_timing([trainer.train_one_update() for _ in range(3)])

    assert run() == run()


def test_resume_from_checkpoint_continues_exactly(tmp_path):
    ppo = small_ppo(buffer_size=256, batch_size=64, max_steps=256 * 4)
    config = {"ppo": ppo, "env": {"skill": "reach", "num_agents": 4}, "run": defaults()["run"]}

    straight = PPOTrainer(PointMassVecEnv(4, seed=5), ppo, seed=5)
    straight_rows = rows_without_timing([straight.train_one_update() for _ in range(4)])

    first = PPOTrainer(PointMassVecEnv(4, seed=5), ppo, seed=5)
    rows = rows_without_timing([first.train_one_update() for _ in range(2)])
    save_checkpoint(tmp_path / "c.pt", first, config, "toy")
    for _ in range(2):
        first.train_one_update()  # the "killed" process goes on a little; must not matter

    second = PPOTrainer(PointMassVecEnv(4, seed=123), ppo, seed=123)  # other seed: all state comes from the file
    second.load_state_dict(load_checkpoint(tmp_path / "c.pt"))
    rows += rows_without_timing([second.train_one_update() for _ in range(2)])
    assert rows == straight_rows
    for (k, a), b in zip(straight.model.state_dict().items(), second.model.state_dict().values()):
        assert torch.equal(a, b), k


def test_the_networks_tanh_is_torchs_to_the_last_bits_and_so_is_its_gradient():
    """ppo.Tanh computes tanh as 2σ(2x) − 1 (faster on the CPU than torch.tanh): within 2·10⁻⁷ of
    torch.tanh over the range a layer sees and beyond, its gradient 1 − tanh² (torch's own backward)."""
    x = torch.linspace(-12.0, 12.0, 200_001, requires_grad=True)
    y = ppo.Tanh()(x)
    assert (y - torch.tanh(x)).abs().max() < 2e-7
    (gradient,) = torch.autograd.grad(y.sum(), x)
    (expected,) = torch.autograd.grad(torch.tanh(x).sum(), x)
    assert (gradient - expected).abs().max() < 5e-7
    assert torch.autograd.gradcheck(ppo.Tanh(), torch.randn(16, dtype=torch.float64, requires_grad=True))
    assert isinstance(ppo.ActorCritic(4, 2, 1, 8).actor_mean[1], ppo.Tanh)
