"""The gait clock (env.gait_period): the observation's gait_clock part, the gait_contact reward
term, its mirror image, and the checks on the configuration."""
import math

import numpy as np
import pytest

from edubiped.envs import OBSERVATION_SIZE, BipedVecEnv, rewards
from edubiped.envs.observations import CLOCK_AT
from edubiped.rl.symmetry import observation_mirror


def _contact(phase, left, right, period=1.0, swing=0.4):
    """gait_contact for one agent at ``phase`` of a stride of ``period`` s with the feet down as given."""
    state = rewards.standing_state(1, clock_phase=np.array([phase]), feet_contact=np.array([[left, right]]),
                                   gait_period=period, swing_seconds=swing)
    return rewards.gait_contact(state, 0)


def test_gait_contact_pays_for_the_feet_the_clock_asks_for():
    # phase 0.1: the left foot swings (0.1 < 0.4 / 1.0), the right stands
    assert _contact(0.1, left=False, right=True) == 1.0
    assert _contact(0.1, left=True, right=True) == 0.0  # the left should be up
    assert _contact(0.1, left=True, right=False) == -1.0  # both wrong
    # phase 0.45: double support; phase 0.7: the right foot swings (0.7 - 0.5 < 0.4)
    assert _contact(0.45, left=True, right=True) == 1.0
    assert _contact(0.7, left=True, right=False) == 1.0
    assert _contact(0.95, left=True, right=True) == 1.0
    # the same phase a whole number of strides later, and a longer stride scaling the same way
    assert _contact(3.1, left=False, right=True) == 1.0
    assert _contact(0.1, left=False, right=True, period=2.0, swing=0.8) == 1.0
    # no clock, no term
    assert rewards.gait_contact(rewards.standing_state(1, feet_contact=np.array([[False, True]])), 0) == 0.0


def test_the_clock_is_observed_only_when_there_is_one():
    assert BipedVecEnv(2).observation_size == OBSERVATION_SIZE
    env = BipedVecEnv(2, config={"gait_period": 1.2, "reward": dict(rewards.WALK, gait_contact=1.0)})
    assert env.observation_size == OBSERVATION_SIZE + 2 == env.single_observation_space.shape[0]
    obs, _ = env.reset(seed=0)
    assert obs[:, CLOCK_AT:].tolist() == [[0.0, 1.0]] * 2  # phase 0 at the start
    for step in range(1, 8):
        obs, _, _, _, info = env.step(np.zeros((2, 14)))
        angle = 2 * math.pi * step * env.control_dt / 1.2
        assert obs[0, CLOCK_AT:] == pytest.approx([math.sin(angle), math.cos(angle)], abs=1e-6)
    assert "gait_contact" in info["reward_terms"]


def test_a_switch_of_skill_restarts_the_clock_and_the_reward_follows_it():
    """A walk begun from a stand starts its stride as at an episode's start: the clock of the agent
    that switches reads phase 0 at once and counts from there; the others' clocks go on."""
    env = BipedVecEnv(2, skill="stand", skills=("stand", "walk"), config={"gait_period": 1.0})
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros((2, 14)))
    env.set_skill([1], "walk")
    assert env.observation()[1, CLOCK_AT:].tolist() == [0.0, 1.0]
    angle = 2 * math.pi * 10 * env.control_dt  # agent 0's, unchanged
    assert env.observation()[0, CLOCK_AT:] == pytest.approx([math.sin(angle), math.cos(angle)], abs=1e-6)
    for step in range(1, 4):
        obs, *_ = env.step(np.zeros((2, 14)))
        for k, decisions in ((0, 10 + step), (1, step)):
            angle = 2 * math.pi * decisions * env.control_dt
            assert obs[k, CLOCK_AT:] == pytest.approx([math.sin(angle), math.cos(angle)], abs=1e-6)
    assert env._out.clock_phase.tolist() == pytest.approx([13 * env.control_dt, 3 * env.control_dt])  # P = 1 s
    assert env._out.time.tolist() == pytest.approx([13 * env.control_dt] * 2)  # time alive goes on


def test_the_mirror_image_of_the_clock_is_half_a_stride_on():
    perm, sign = observation_mirror(gait_clock=True)
    plain_perm, plain_sign = observation_mirror()
    assert len(perm) == OBSERVATION_SIZE + 2
    assert (perm[:OBSERVATION_SIZE] == plain_perm).all() and (sign[:OBSERVATION_SIZE] == plain_sign).all()
    angle = 2 * math.pi * 0.3
    clock = np.array([math.sin(angle), math.cos(angle)])
    half_on = np.array([math.sin(angle + math.pi), math.cos(angle + math.pi)])
    assert (sign[CLOCK_AT:] * clock[perm[CLOCK_AT:] - CLOCK_AT]) == pytest.approx(half_on)


def test_a_clock_shorter_than_a_swing_or_switched_on_later_is_refused():
    with pytest.raises(ValueError, match="gait_period = 0.3 must be longer than env.swing_seconds"):
        BipedVecEnv(1, config={"gait_period": 0.3})
    with pytest.raises(ValueError, match="gait_period"):
        BipedVecEnv(1, config={"gait_period": -1.0})
    env = BipedVecEnv(1)
    with pytest.raises(ValueError, match="change the observation's size"):
        env.config = dict(env.config, gait_period=1.0)


def test_the_acceptance_runs_a_policy_in_the_clock_it_was_trained_with():
    from types import SimpleNamespace

    from edubiped import pretrained

    def trained_with(period):
        return SimpleNamespace(metadata={"config": {"env": {"gait_period": period}}})

    assert pretrained.gait_period(trained_with(1.0)) == 1.0
    assert pretrained.gait_period(SimpleNamespace(metadata={"config": {"env": {}}})) == 0.0
    assert pretrained.gait_period(lambda obs: obs) == 0.0  # a bare callable: no clock

    class Still:  # stands on its ready stance (action 0), in whatever clock it is given
        def __init__(self, period):
            self.metadata = trained_with(period).metadata

        def __call__(self, obs):
            assert obs.shape[-1] == OBSERVATION_SIZE + (2 if self.metadata["config"]["env"]["gait_period"] else 0)
            return np.zeros(obs.shape[:-1] + (14,), np.float32)

    report = pretrained.acceptance(seeds=1, seconds=0.3, policies={"walk": Still(1.0), "stand": Still(1.5)})
    assert report["walk"]["episodes"] == 1 and report["stand"]["episodes"] == 1  # each in its own clock
    assert not report["switching"]["passed"] and "different gait clocks" in report["switching"]["not_run"]


def test_a_policy_without_a_clock_reads_the_observation_without_it():
    from edubiped.envs.observations import fit_observation

    obs = np.arange(2 * (OBSERVATION_SIZE + 2), dtype=np.float32).reshape(2, -1)
    assert fit_observation(obs, OBSERVATION_SIZE + 2) is obs
    assert np.array_equal(fit_observation(obs, OBSERVATION_SIZE), obs[:, :OBSERVATION_SIZE])
    with pytest.raises(ValueError, match="the policy observes 120 values, this observation has 118: it lacks gait_clock"):
        fit_observation(obs[:, :OBSERVATION_SIZE], OBSERVATION_SIZE + 2)


def test_the_cadence_follows_the_commanded_speed():
    """With env.gait_cadence_exponent α the clock's period is P₀ (1 m/s / v̂)^α: the phase advances
    a decision's share of that stride (at α = 0.5, 1.5 m/s: 1.22 strides a second), and restarts at a
    switch of skill."""
    assert rewards.clock_period(1.0, 0.5, 1.5) == pytest.approx(1.5 ** -0.5)
    assert rewards.clock_period(1.0, 0.5, 0.0) == pytest.approx(0.25 ** -0.5)  # slowest followed: 0.25 m/s
    assert rewards.clock_period(1.0, 0.0, 1.5) == 1.0
    env = BipedVecEnv(2, "walk", config=dict(gait_period=1.0, gait_cadence_exponent=0.5), skills=("walk", "stand"))
    env.reset(seed=0)
    env.set_target_velocity([1.5, 0.5])
    for _ in range(10):
        env.step(np.zeros((2, 14)))
    expected = [10 * env.control_dt / rewards.clock_period(1.0, 0.5, v) for v in (1.5, 0.5)]
    assert env._out.clock_phase.tolist() == pytest.approx(expected)
    env.set_skill([0], "stand")
    env.step(np.zeros((2, 14)))
    assert env._out.clock_phase[0] == pytest.approx(env.control_dt / rewards.clock_period(1.0, 0.5, 0.0))


def test_the_clock_pauses_at_rest_where_asked_and_a_policy_brings_its_clock_rule():
    """With env.gait_clock_pauses the phase stands still while the commanded speed and turn rate are
    both 0 (a stand) and runs on from there when either is not; without it the clock runs at rest.
    A policy trained so carries the rule into the env it runs in (``checkpoints.env_config``)."""
    from edubiped.rl.checkpoints import env_config

    for pauses in (True, False):
        env = BipedVecEnv(3, "walk", config=dict(gait_period=1.0, gait_cadence_exponent=0.5, turn_rate=0.0,
                                                 gait_clock_pauses=pauses))
        env.reset(seed=0)
        env.set_target_velocity([1.0, 0.0, 0.0])
        env.set_turn_rate([0.0, 0.0, 0.3])  # agent 2 turns in place: not at rest
        for _ in range(5):
            env.step(np.zeros((3, 14)))
        moving = 5 * env.control_dt / rewards.clock_period(1.0, 0.5, 1.0)
        at_rest = 0.0 if pauses else 5 * env.control_dt / rewards.clock_period(1.0, 0.5, 0.0)
        assert env._out.clock_phase.tolist() == pytest.approx([moving, at_rest, 5 * env.control_dt
                                                               / rewards.clock_period(1.0, 0.5, 0.0)])
        env.set_target_velocity([1.0, 1.0, 0.0])
        env.step(np.zeros((3, 14)))
        assert env._out.clock_phase[1] == pytest.approx(at_rest + env.control_dt)  # runs on from where it stood
    trained = type("Policy", (), {"metadata": {"obs_dim": 121, "config": {"env": {
        "gait_period": 1.0, "gait_cadence_exponent": 0.5, "gait_clock_pauses": True}}}})()
    assert env_config(trained) == {"gait_period": 1.0, "gait_cadence_exponent": 0.5, "gait_clock_pauses": True,
                                   "turn_rate": 0.0}


def test_the_air_time_asks_for_the_clocks_swing_where_the_cadence_follows_the_speed():
    """With env.gait_cadence_exponent α the clock's swing at v̂ lasts swing_seconds P(v̂) / P₀; the
    air_time term asks for that swing (a step of it breaks even), without α for swing_seconds."""
    def air_time(t_air, speed, exponent):
        state = rewards.standing_state(1, touchdown_air_time=np.array([[t_air, 0.0]]), target_velocity=np.array([speed]),
                                       gait_period=1.0, swing_seconds=0.4, cadence_exponent=exponent)
        return rewards.air_time(state, 0)

    swing = 0.4 * rewards.clock_period(1.0, 0.5, 1.5)  # 0.327 s at 1.5 m/s
    assert air_time(swing, 1.5, 0.5) == pytest.approx(0.0, abs=1e-12)
    assert air_time(0.4, 1.5, 0.5) == pytest.approx(0.4 - swing)  # a longer step earns
    assert air_time(0.4, 1.0, 0.5) == pytest.approx(0.0)  # at the reference speed, swing_seconds
    assert air_time(swing, 1.5, 0.0) == pytest.approx(swing - 0.4)  # without α: 0.4 s asked at every speed
    slow = 0.4 * rewards.clock_period(1.0, 0.5, 0.5)  # 0.566 s at 0.5 m/s: a longer stride, a longer swing
    assert air_time(1.0, 0.5, 0.5) == pytest.approx(1.0 - slow) and air_time(2.0, 0.5, 0.5) == pytest.approx(slow)


def test_a_ramp_grows_the_cadence_exponent_over_the_first_steps_of_a_training(tmp_path, monkeypatch):
    """env.gait_cadence_ramp N: α = gait_cadence_exponent · min(n / N, 1) after n env steps of the
    training, set on the env before each round (the clock then runs at that α's period); evaluation
    and play keep gait_cadence_exponent."""
    from edubiped.config import load_config
    from edubiped.rl.training import train_run

    assert rewards.ramped_cadence_exponent({"gait_cadence_exponent": 1.0, "gait_cadence_ramp": 0}, 5) == 1.0
    assert rewards.ramped_cadence_exponent({"gait_cadence_exponent": 0.8, "gait_cadence_ramp": 1000}, 250) == 0.2
    assert rewards.ramped_cadence_exponent({"gait_cadence_exponent": 0.8, "gait_cadence_ramp": 1000}, 3000) == 0.8
    env = BipedVecEnv(1, "walk", config=dict(gait_period=1.0, gait_cadence_exponent=0.0))
    env.reset(seed=0)
    env.set_target_velocity([1.5])
    env.step(np.zeros((1, 14)))
    env.set_cadence_exponent(1.0)
    env.step(np.zeros((1, 14)))  # one decision at a stride a second, one at 1.5 strides a second
    assert env._out.clock_phase[0] == pytest.approx(env.control_dt * (1.0 + 1.5))
    assert env.config["gait_cadence_exponent"] == 1.0

    set_to = []
    monkeypatch.setattr(BipedVecEnv, "set_cadence_exponent", lambda self, exponent: set_to.append(exponent))
    config = load_config("walk", ["env.num_agents=4", "ppo.buffer_size=128", "ppo.batch_size=64", "ppo.num_layers=1",
                                  "ppo.hidden_units=16", "ppo.max_steps=512", "run.threads=1",
                                  "curriculum.enabled=false", "env.gait_cadence_exponent=1.0",
                                  "env.gait_cadence_ramp=256"])
    train_run(config, tmp_path / "ramp", echo=lambda line: None, make_plots_at_end=False)
    assert set_to == [0.0, 0.5, 1.0, 1.0]
