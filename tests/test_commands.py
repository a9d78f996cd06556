"""The player's commands as part of the task: a commanded speed and turn rate (env.target_velocity,
env.turn_rate, env.command_interval), the observation and reward in the commanded heading's axes."""
import math
import re

import numpy as np
import pytest
import torch

from edubiped.envs import OBSERVATION_SIZE, BipedVecEnv, rewards
from edubiped.envs.observations import OBSERVATION_SLICES, fit_observation, follow_command, parts_of_size
from edubiped.rl.checkpoints import add_inputs
from edubiped.rl.ppo import ActorCritic, RunningObsNormalizer
from edubiped.rl.symmetry import observation_mirror

CLOCK = dict(gait_period=1.0)


def _run(config, decisions=40, seed=3, n=3):
    """obs, rewards and infos of ``n`` agents under fixed random actions."""
    env = BipedVecEnv(n, "walk", config=config, seed=seed)
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    observations, rewards_, infos = [obs], [], [info]
    for _ in range(decisions):
        obs, reward, _, _, info = env.step(rng.uniform(-0.3, 0.3, (n, 14)))
        observations.append(obs)
        rewards_.append(reward)
        infos.append(info)
    return env, np.array(observations), np.array(rewards_), infos


def test_a_turn_rate_of_zero_changes_nothing_but_the_observed_command():
    """With nothing turning the commanded axes are the world's: the same observation (and the turn
    rate, 0, as one value more) and the same reward as an env without a turn command."""
    _, plain_obs, plain_reward, _ = _run(CLOCK)
    env, obs, reward, _ = _run(dict(CLOCK, turn_rate=0.0))
    assert env.observation_size == OBSERVATION_SIZE + 3
    assert np.array_equal(obs[..., :OBSERVATION_SIZE + 2], plain_obs)
    assert (obs[..., OBSERVATION_SIZE + 2] == 0.0).all()
    assert np.array_equal(reward, plain_reward)


def test_the_commanded_heading_turns_at_the_commanded_rate():
    env, obs, _, infos = _run(dict(CLOCK, turn_rate=0.5), decisions=20)
    assert infos[-1]["turn_rate"] == pytest.approx([0.5] * 3)
    assert infos[-1]["commanded_heading"] == pytest.approx([0.5 * 20 * env.control_dt] * 3)
    assert (obs[1:, :, env._rules.turn_at] == np.float32(0.5)).all()
    # the heading part is the pelvis yaw from the commanded heading: the biped turns less than it
    yaw_from_command = np.arctan2(obs[-1, :, OBSERVATION_SLICES["heading"].start + 1],
                                  obs[-1, :, OBSERVATION_SLICES["heading"].start])
    assert (yaw_from_command < -0.2).all()


def test_follow_command_keeps_a_pelvis_on_the_turning_path_on_it():
    """A pelvis that moves along the commanded arc (speed v, turn rate ω) stays on the path: its
    offset across the heading stays near 0; one that walks straight on drifts off it."""
    v, omega, dt = 1.0, 0.5, 0.03
    command = np.zeros(3)
    x = y = psi = 0.0
    for _ in range(300):
        x, y, psi = x + v * dt * math.cos(psi + 0.5 * omega * dt), y + v * dt * math.sin(psi + 0.5 * omega * dt), \
            psi + omega * dt
        follow_command(command, omega, x, y, dt)
    assert command[0] == pytest.approx(psi)
    lateral = -math.sin(command[0]) * (x - command[1]) + math.cos(command[0]) * (y - command[2])
    assert abs(lateral) < 1e-3  # 9 m along an arc of 2 m radius
    straight = np.zeros(3)
    for step in range(1, 101):  # a pelvis that walks straight on along +x while the path turns left
        follow_command(straight, omega, v * dt * step, 0.0, dt)
    x = v * dt * 100
    lateral = -math.sin(straight[0]) * (x - straight[1]) + math.cos(straight[0]) * (0.0 - straight[2])
    assert lateral < -0.3  # right of the path


def test_new_commands_are_drawn_within_the_ranges_and_repeat_with_the_seed():
    config = dict(CLOCK, target_velocity=[0.4, 1.6], turn_rate=[-0.7, 0.7], command_interval=0.3)
    _, _, _, infos = _run(config, decisions=60)
    speeds = np.array([info["target_velocity"] for info in infos])
    turns = np.array([info["turn_rate"] for info in infos])
    assert ((0.4 <= speeds) & (speeds <= 1.6)).all() and ((-0.7 <= turns) & (turns <= 0.7)).all()
    changes = (np.diff(turns, axis=0) != 0).sum(axis=0)
    assert (changes >= 2).all()  # 1.8 s at a new command every 0.15-0.45 s, with no episode ending
    assert ((np.diff(speeds, axis=0) != 0).sum(axis=0) == changes).all()  # speed and turn drawn together
    _, _, _, again = _run(config, decisions=60)
    assert np.array_equal(turns, [info["turn_rate"] for info in again])


def test_the_turn_term_tracks_the_commanded_turn_rate():
    state = rewards.standing_state(3, yaw_rate=np.array([0.0, 0.5, -0.2]), turn_rate=np.array([0.0, 0.3, 0.3]))
    assert [rewards.TERMS["turn"](state, k) for k in range(3)] == pytest.approx([0.0, -0.2, -0.5])
    assert rewards.JOYSTICK["turn"] > 0 and "turn" not in rewards.WALK


def test_env_turn_rate_is_checked():
    for bad in ([0.7, -0.7], 4.0, "left", [0.1]):
        with pytest.raises(ValueError, match="turn_rate"):
            BipedVecEnv(1, "walk", config=dict(turn_rate=bad))
    with pytest.raises(ValueError, match="command_interval"):
        BipedVecEnv(1, "walk", config=dict(command_interval=-1.0))


def test_a_policy_without_the_turn_input_reads_around_it_and_joins_it_at_zero():
    n = OBSERVATION_SIZE + 3
    assert parts_of_size(n) == (True, True) and parts_of_size(OBSERVATION_SIZE + 1) == (False, True)
    obs = np.arange(2 * n, dtype=np.float32).reshape(2, n)
    assert np.array_equal(fit_observation(obs, OBSERVATION_SIZE + 2), obs[:, :-1])
    assert np.array_equal(fit_observation(obs, OBSERVATION_SIZE + 1), obs[:, list(range(OBSERVATION_SIZE)) + [n - 1]])
    with pytest.raises(ValueError, match="it lacks turn_rate"):
        fit_observation(obs[:, :-1], OBSERVATION_SIZE + 1)
    torch.manual_seed(0)
    model = ActorCritic(OBSERVATION_SIZE + 2, 14, num_layers=1, hidden_units=16)
    normalizer = RunningObsNormalizer(OBSERVATION_SIZE + 2)
    normalizer.update(torch.randn(50, OBSERVATION_SIZE + 2))
    state = {"model": model.state_dict(), "normalizer": normalizer.state_dict(), "obs_dim": OBSERVATION_SIZE + 2}
    grown = add_inputs(state, n)
    assert grown["obs_dim"] == n
    bigger = ActorCritic(n, 14, num_layers=1, hidden_units=16)
    bigger.load_state_dict(grown["model"])
    wide = RunningObsNormalizer(n)
    wide.load_state_dict(grown["normalizer"])
    x = torch.randn(5, n)
    with torch.no_grad():
        before = model.actor_mean(normalizer.normalize(x[:, :-1]))
        after = bigger.actor_mean(wide.normalize(x))
    assert torch.equal(before, after)  # acts exactly as before until training reads the new input


def test_an_input_that_never_varied_in_training_joins_at_zero_weight_when_it_starts_a_run():
    """A walk trained at one commanded speed saw that input constant: its normaliser's variance is
    ~1e-11, so a varying speed would read as ±10. Starting a run, the input joins as a new one: its
    first-layer weights 0, its variance 1, its mean the constant; the policy acts as before where the
    input is the constant and is unmoved by it elsewhere; the inputs that varied are untouched."""
    from edubiped.envs import OBSERVATION_SLICES

    n, speed = OBSERVATION_SIZE + 2, OBSERVATION_SLICES["target_velocity"].start
    torch.manual_seed(0)
    model = ActorCritic(n, 14, num_layers=1, hidden_units=16)
    normalizer = RunningObsNormalizer(n)
    data = torch.randn(20000, n)
    data[:, speed] = 1.0  # walk.toml's one speed
    normalizer.update(data)
    others = torch.arange(n) != speed
    assert normalizer.var[speed] < 1e-8 and bool(torch.all(normalizer.var[others] > 0.5))
    state = {"model": model.state_dict(), "normalizer": normalizer.state_dict(), "obs_dim": n}
    opened = add_inputs(state, n)
    for first_layer in ("actor_mean.0.weight", "critic.0.weight"):
        weight, before = opened["model"][first_layer], state["model"][first_layer]
        assert torch.all(weight[:, speed] == 0) and bool(torch.any(before[:, speed] != 0))
        assert torch.equal(torch.cat([weight[:, :speed], weight[:, speed + 1:]], 1),
                           torch.cat([before[:, :speed], before[:, speed + 1:]], 1))
    assert opened["normalizer"]["var"][speed] == 1.0 and opened["normalizer"]["mean"][speed] == normalizer.mean[speed]
    started = ActorCritic(n, 14, num_layers=1, hidden_units=16)
    started.load_state_dict(opened["model"])
    fresh = RunningObsNormalizer(n)
    fresh.load_state_dict(opened["normalizer"])
    x = data[:5].clone()
    with torch.no_grad():
        before = model.actor_mean(normalizer.normalize(x))
        after = started.actor_mean(fresh.normalize(x))
        assert torch.allclose(before, after, atol=1e-5)  # at the one speed it trained at, as before
        x[:, speed] = 0.4  # asked another: the old lens read this as -10, now it is not read until learned
        assert torch.allclose(started.actor_mean(fresh.normalize(x)), after, atol=1e-6)
        assert not torch.allclose(model.actor_mean(normalizer.normalize(x)), before, atol=1e-2)


def test_the_mirror_image_turns_the_other_way():
    perm, sign = observation_mirror(gait_clock=True, turning=True)
    plain_perm, plain_sign = observation_mirror(gait_clock=True)
    assert np.array_equal(perm[:-1], plain_perm) and np.array_equal(sign[:-1], plain_sign)
    assert perm[-1] == len(perm) - 1 and sign[-1] == -1.0


def test_each_skill_its_own_commands_and_reward_in_a_multiskill_env():
    """multiskill.skill_env: the walk under commands and turning, the stand not asked to turn and
    rewarded as upright_stand; a switch gives the agent its new skill's own turn rate; a key a skill
    may not set, or a skill the run lacks, is one line."""
    from edubiped.config import ConfigError, load_config
    from edubiped.rl import multiskill

    tiny = ["env.num_agents=4", "ppo.buffer_size=128", "ppo.batch_size=64", "ppo.num_layers=1",
            "ppo.hidden_units=16", "run.threads=1", "multiskill.policy_ppo={}"]
    config = load_config("joystick_stand", tiny)
    env = multiskill.make_multiskill_env(config, seed=0)
    assert env.turning and env.observation_size == OBSERVATION_SIZE + 3
    assert env.skill_configs["walk"]["reward"] == rewards.JOYSTICK_TRACKING
    assert env.skill_configs["stand"]["reward"] == rewards.UPRIGHT_STAND
    assert env.skill_configs["stand"]["turn_rate"] is None and env.skill_configs["walk"]["turn_rate"] == [-0.7, 0.7]
    env.reset(seed=0)
    env.set_skill(None, "walk")
    env.set_turn_rate(0.6)
    env.set_skill([1], "stand")
    assert env.state.turn.tolist() == [0.6, 0.0, 0.6, 0.6]
    for bad, message in (("{stand={push_force=1.0}}", "push_force is one for every skill"),
                         ("{jump={reward=\"walk\"}}", "names 'jump', which is not a skill of this run")):
        with pytest.raises(ConfigError, match=re.escape(message)):
            multiskill.check_multiskill(load_config("joystick_stand", tiny + [f"multiskill.skill_env={bad}"]))


def test_scripted_commands_drive_the_skills_and_count_the_switches():
    """run_episodes' commands: under STAND_BELOW the agents stand (turn 0), above it they walk at the
    commanded speed and turn rate; every change of skill is counted."""
    from edubiped.rl.evaluation import STAND_BELOW, run_episodes

    env = BipedVecEnv(2, "walk", skills=("walk", "stand"), config=dict(CLOCK, turn_rate=0.0))
    seen = []

    def commands(time):
        return (0.0, 0.5) if 0.3 <= time < 0.6 else (1.2, 0.4)

    records, _, _ = run_episodes(env, lambda obs: np.zeros((len(obs), 14)), commands=commands, decisions=30,
                                 on_step=lambda info, done: seen.append((env.active_skills().tolist(),
                                                                         info["target_velocity"].tolist(),
                                                                         info["turn_rate"].tolist())))
    skills, speeds, turns = zip(*seen)
    assert skills[0] == ["walk", "walk"] and speeds[0] == [1.2, 1.2] and turns[0] == [0.4, 0.4]
    assert skills[15] == ["stand", "stand"] and speeds[15] == [0.0, 0.0] and turns[15] == [0.0, 0.0]
    assert skills[-1] == ["walk", "walk"] and STAND_BELOW > 0.0
    assert records["switches"].tolist() == [2, 2] or records["fell"].any()
