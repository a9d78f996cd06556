"""The locomotion environment: Gymnasium conformance, determinism, rewards, termination, errors."""
import os
import pathlib
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import edubiped  # noqa: F401  (registers the ids)
from edubiped.envs import rewards
from edubiped.envs import OBSERVATION_SIZE, BipedEnv, BipedVecEnv, observation_table
from extras import require

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("env_id", ["EduBiped-Walk-v0", "EduBiped-Stand-v0"])
def test_check_env(env_id):
    env = gymnasium.make(env_id)
    # The registered env's render check would open a "human" window; the spec-less env checks
    # the rest, render included, and rgb_array is checked by test_rgb_array_frames_show_the_biped.
    check_env(BipedEnv(skill=env.unwrapped.skill))
    assert env.spec.max_episode_steps == 1000
    obs, info = env.reset(seed=0)
    assert obs.shape == (OBSERVATION_SIZE,) and obs.dtype == np.float32
    for key in ("pelvis_position", "pelvis_velocity", "target_velocity", "fell", "unstable"):
        assert key in info


def test_same_seed_same_trajectory():
    """Two runs in this process, on this machine: bit for bit alike on any CPU (another CPU may give
    another trajectory, never two on one)."""

    def run(seed):
        env = BipedEnv()
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(1)
        out = [obs]
        for _ in range(30):
            obs, *_ = env.step(rng.uniform(-1, 1, 14))
            out.append(obs)
        return np.array(out)

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_vector_env_equals_single_envs():
    n, seed = 3, 10
    actions = np.random.default_rng(0).uniform(-1, 1, (40, n, 14))
    vec = BipedVecEnv(n)
    obs_vec, _ = vec.reset(seed=seed)
    vec_obs, vec_rewards = [obs_vec], []
    for a in actions:
        obs, r, *_ = vec.step(a)
        vec_obs.append(obs)
        vec_rewards.append(r)
    for i in range(n):
        single = BipedEnv()
        obs, _ = single.reset(seed=seed + i)
        assert np.array_equal(obs, vec_obs[0][i])
        for t, a in enumerate(actions):
            obs, r, terminated, truncated, _ = single.step(a[i])
            if terminated or truncated:
                break  # the vector env has auto-reset this agent; stop comparing
            assert np.array_equal(obs, vec_obs[t + 1][i])
            assert r == vec_rewards[t][i]


def test_zero_action_stands_and_truncates_at_the_time_limit():
    env = BipedEnv(config={"episode_steps": 50})
    env.reset(seed=0)
    for t in range(50):
        _, _, terminated, truncated, info = env.step(np.zeros(14))
        assert not terminated
    assert truncated and not info["fell"]


def _state(n=2, **fields):
    return rewards.standing_state(n, **fields)


def _per_agent(term, state):
    """A reward term's value for each agent of ``state``."""
    return [term(state, k) for k in range(len(state.target_velocity))]


def test_reward_terms_on_hand_built_states():
    # upright is highest upright and lowest lying down
    up = _per_agent(rewards.upright, _state(pelvis_up=np.array([1.0, 0.0]), torso_up=np.array([1.0, 0.0])))
    assert up[0] == 1.0 and up[1] == 0.0
    # effort grows with the actions
    effort = _per_agent(rewards.effort, _state(actions=np.stack([np.full(14, 0.1), np.full(14, 0.9)])))
    assert effort[1] < effort[0] <= 0.0
    # velocity matching is best at the target
    v = _per_agent(rewards.velocity, _state(average_velocity=np.array([[1.0, 0.0], [0.2, 0.0]])))
    assert v[0] == 0.0 and v[1] == pytest.approx(-0.8)
    # the phase terms reward alternation and penalise double support
    assert _per_agent(rewards.phase_bonus, _state(touchdown_alternates=np.array([True, False]))) == [1.0, 0.0]
    assert _per_agent(rewards.phase_penalty, _state(feet_contact=np.array([[True, True], [True, False]]))) == [-1.0, 0.0]
    # legs swinging in phase are penalised, in anti-phase not
    limb = _per_agent(rewards.limb, _state(hip_pitch_velocity=np.array([[2.0, -2.0], [2.0, 2.0]])))
    assert limb[0] == 0.0 and limb[1] < 0.0
    assert _per_agent(rewards.height, _state(pelvis_height=np.array([0.9, 0.4]))) == [0.0, -0.5]
    assert _per_agent(rewards.termination, _state(terminated=np.array([False, True]))) == [0.0, -1.0]
    assert _per_agent(rewards.joints_at_limit, _state(actions=np.stack([np.zeros(14), np.ones(14)])))[1] == -1.0
    # a step as long as swing_seconds (0.4 s) earns, a shuffle costs, standing on one leg pays no more than 2 t_s
    air = _per_agent(rewards.air_time, _state(3, touchdown_air_time=np.array([[0.6, 0.0], [0.0, 0.1], [3.0, 0.0]])))
    assert air == pytest.approx([0.2, -0.3, 0.4])
    assert _per_agent(rewards.air_time, _state()) == [0.0, 0.0]  # no touchdown, nothing
    assert _per_agent(rewards.flight, _state(feet_contact=np.array([[False, False], [False, True]]))) == [-1.0, 0.0]


def test_touchdowns_time_each_foot_in_the_air():
    from edubiped.envs.kernels import _touchdowns

    touchdowns = _touchdowns.py_func
    feet_before, air, at_touchdown, last = np.array([True, True]), np.zeros(2), np.zeros(2), -1
    dt = 0.03
    left_up_for = 5  # decisions: the left foot swings 5 decisions, then lands
    for step in range(left_up_for):
        _, last = touchdowns(False, True, feet_before, last, air, at_touchdown, dt)
        assert at_touchdown.tolist() == [0.0, 0.0]
    assert air == pytest.approx([left_up_for * dt, 0.0])
    alternates, last = touchdowns(True, True, feet_before, last, air, at_touchdown, dt)
    assert at_touchdown == pytest.approx([left_up_for * dt, 0.0]) and last == 0 and not alternates
    _, last = touchdowns(True, False, feet_before, last, air, at_touchdown, dt)
    assert at_touchdown.tolist() == [0.0, 0.0] and air == pytest.approx([0.0, dt])
    alternates, last = touchdowns(True, True, feet_before, last, air, at_touchdown, dt)
    assert alternates and last == 1 and at_touchdown == pytest.approx([0.0, dt])


def test_evaluate_terms_rows_follow_the_order_of_TERMS():
    rng = np.random.default_rng(0)
    n = 5
    state = _state(n, average_velocity=rng.normal(size=(n, 2)), pelvis_up=rng.uniform(-1, 1, n),
                   torso_up=rng.uniform(-1, 1, n), pelvis_forward=rng.uniform(-1, 1, n),
                   pelvis_height=rng.uniform(0.3, 1.0, n), pelvis_lateral=rng.normal(size=n),
                   pelvis_speed=rng.uniform(0, 1, n),
                   feet_contact=rng.random((n, 2)) < 0.5, touchdown_alternates=rng.random(n) < 0.5,
                   hip_pitch_velocity=rng.normal(size=(n, 2)), actions=rng.uniform(-1, 1, (n, 14)),
                   time_alive=rng.uniform(0, 40, n), terminated=rng.random(n) < 0.5)
    values = np.empty((len(rewards.TERMS), n))
    rewards.evaluate_terms(state, values)
    for row, (name, term) in zip(values, rewards.TERMS.items()):
        assert np.allclose(row, _per_agent(term, state), rtol=0, atol=1e-15), name
    reward, parts = rewards.compute(rewards.STAND, state)
    assert list(parts) == list(rewards.STAND)
    for name, weight in rewards.STAND.items():
        assert np.allclose(parts[name], weight * np.array(_per_agent(rewards.TERMS[name], state)), rtol=0, atol=1e-15)
    assert np.allclose(reward, sum(parts.values()), rtol=0, atol=1e-12)


def test_reward_terms_in_info_sum_to_the_reward():
    env = BipedEnv()
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(14))
    assert set(info["reward_terms"]) == set(rewards.WALK)
    assert sum(info["reward_terms"].values()) == pytest.approx(reward, abs=1e-5)


def test_the_stillness_term_is_the_pelvis_speed_the_observation_shows():
    """stillness = exp(-(|v_xy| / 0.2)²) of the pelvis at the decision, |v_xy| from the first two entries
    of body_velocity (heading axes keep the world's vertical), in any direction; a biped pushed
    sideways earns less."""
    from edubiped.envs import OBSERVATION_SLICES as part

    env = BipedEnv(config={"skill": "stand", "reward": {"stillness": 1.0}, "push_force": 150.0,
                           "push_interval": 0.2})
    env.reset(seed=3)
    charged = []
    for _ in range(40):
        obs, reward, terminated, truncated, info = env.step(np.zeros(14))
        speed = np.hypot(*obs[part["body_velocity"]][:2])
        bonus = np.exp(-(speed / rewards.STILLNESS_SPEED) ** 2)
        assert info["reward_terms"]["stillness"] == pytest.approx(bonus, abs=1e-6) == reward
        charged.append(speed)
        if terminated or truncated:
            break
    assert max(charged) > 0.1  # the pushes moved it: the bonus is not 1 throughout


def test_the_action_rate_term_charges_the_change_of_the_clipped_actions_since_the_last_decision():
    """action_rate = -mean((a - a_prev)²) over the 14 joints, a the clipped actions; a_prev is 0 (the
    middle of the ranges) at an episode's start, also after an autoreset of the vector env."""
    env = BipedEnv(config={"skill": "stand", "reward": {"action_rate": 1.0}})
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    previous = np.zeros(14)
    for _ in range(5):
        actions = rng.uniform(-1.5, 1.5, 14)  # beyond the range, clipped to [-1, 1] first
        _, reward, _, _, info = env.step(actions)
        expected = -np.mean((np.clip(actions, -1, 1) - previous) ** 2)
        assert info["reward_terms"]["action_rate"] == pytest.approx(expected, abs=1e-6) == reward  # float32 reward
        previous = np.clip(actions, -1, 1)
    _, reward, _, _, _ = env.step(previous)
    assert reward == 0.0  # the same actions again: no change
    env.reset(seed=1)
    _, reward, _, _, _ = env.step(np.full(14, 0.5))
    assert reward == pytest.approx(-0.25)  # from 0 after a reset, not from the last episode's actions

    vec = BipedVecEnv(num_agents=2, config={"skill": "stand", "reward": {"action_rate": 1.0},
                                            "termination_height": 2.0})  # every decision ends the episode
    vec.reset(seed=0)
    for _ in range(2):
        _, reward, terminated, _, _ = vec.step(np.full((2, 14), 0.5))
        assert terminated.all() and reward == pytest.approx(-0.25)  # each from a fresh start


def test_each_termination_rule():
    # torso tilt: pull the torso forward hard
    env = BipedEnv(config={"termination_angle": 10.0, "terminate_on_contact": False, "termination_height": 0.0})
    env.reset(seed=0)
    action = np.zeros(14)
    action[0] = 1.0  # waist pitch forward
    assert any(env.step(action)[2] for _ in range(60))
    # height: collapse the knees
    env = BipedEnv(config={"termination_angle": 180.0, "terminate_on_contact": False, "termination_height": 0.9})
    env.reset(seed=0)
    action = np.zeros(14)
    action[5] = action[11] = 1.0  # knees bend fully
    assert any(env.step(action)[2] for _ in range(60))
    # contact: fall over; with contact termination only, the episode ends when a non-foot body lands
    env = BipedEnv(config={"termination_angle": 180.0, "termination_height": 0.0})
    env.reset(seed=0)
    env.push((600.0, 0.0, 0.0), 0.3)
    ended = False
    for _ in range(150):
        _, _, terminated, _, info = env.step(np.zeros(14))
        if terminated:
            ended = True
            assert info["fell"]
            break
    assert ended


def test_observation_table_matches_the_docs():
    from edubiped.envs.config import config_table

    doc = (ROOT / "docs" / "environment.md").read_text()
    assert observation_table() in doc
    assert rewards.reward_table() in doc
    assert config_table() in doc
    *_, last_part, clock_row, turn_row = observation_table().splitlines()
    assert last_part.split("|")[1].strip().endswith(str(OBSERVATION_SIZE - 1))
    assert clock_row.split("|")[1].strip() == f"{OBSERVATION_SIZE}-{OBSERVATION_SIZE + 1}"
    assert turn_row.split("|")[1].strip() == f"{OBSERVATION_SIZE + 2}"


def test_every_observation_part_is_written():
    """The kernels write each part of OBSERVATION_LAYOUT at its own slice: nothing stays unwritten
    (a new part in the layout that no kernel writes fails here), and the parts read back as the
    quantities they name."""
    from edubiped.envs import OBSERVATION_SLICES as part

    env = BipedVecEnv(2)
    for step in (lambda: env.reset(seed=0)[0], lambda: env.step(np.zeros((2, 14)))[0]):
        env.state.obs[:] = np.nan
        obs = step()
        assert np.isfinite(obs).all(), [name for name, s in part.items() if not np.isfinite(obs[:, s]).all()]
    q = env.scene.q[0]
    assert obs[0, part["pelvis_height"]][0] == pytest.approx(q[2], abs=1e-6)
    assert obs[0, part["pelvis_lateral"]][0] == pytest.approx(q[1], abs=1e-6)
    assert np.linalg.norm(obs[0, part["heading"]]) == pytest.approx(1.0, abs=1e-6)
    assert np.linalg.norm(obs[0, part["pelvis_gravity"]]) == pytest.approx(1.0, abs=1e-6)
    assert obs[0, part["target_velocity"]][0] == pytest.approx(1.0)


def test_bad_actions_and_configs():
    env = BipedEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.full(14, np.nan))
    with pytest.raises(ValueError, match=r"shape \(14,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="unknown reward term 'speed'; valid terms: velocity"):
        BipedEnv(config={"reward": {"speed": 1.0}})
    with pytest.raises(ValueError, match="unknown skill 'run'; valid skills: walk, stand"):
        BipedEnv(skill="run")
    with pytest.raises(ValueError, match=r"unknown key env.gravity; valid \[env\] keys: skill"):
        BipedEnv(config={"gravity": 3})
    with pytest.raises(ValueError, match=r"env.decision_period = 0 is out of range; valid: an int in \[1, 100\]"):
        BipedEnv(config={"decision_period": 0})
    with pytest.raises(ValueError, match=r"env.physics_dt = 0.5 is out of range; valid: seconds in \(0, 0.01\]"):
        BipedEnv(config={"physics_dt": 0.5})
    with pytest.raises(ValueError, match=r"env.height_threshold = 0.0 is out of range"):
        BipedEnv(config={"height_threshold": 0.0})  # the height penalty divides by it


def test_target_velocity_range_and_pushes():
    vec = BipedVecEnv(4, config={"target_velocity": [0.5, 1.5], "push_force": 200.0, "push_interval": 0.1})
    obs, info = vec.reset(seed=0)
    targets = info["target_velocity"]
    assert np.all((targets >= 0.5) & (targets <= 1.5)) and len(set(targets)) == 4
    for _ in range(10):
        vec.step(np.zeros((4, 14)))
    assert np.any(vec.scene.external_force != 0.0)


def test_get_state_set_state_continues_bit_for_bit():
    actions = np.random.default_rng(2).uniform(-1, 1, (30, 2, 14))
    env = BipedVecEnv(2)
    env.reset(seed=5)
    for a in actions[:10]:
        env.step(a)
    state = env.get_state()
    expected = [env.step(a)[0] for a in actions[10:]]
    other = BipedVecEnv(2)
    other.reset(seed=99)
    other.set_state(state)
    for a, obs in zip(actions[10:], expected):
        assert np.array_equal(other.step(a)[0], obs)


def test_rgb_array_frames_show_the_biped():
    require("pyvista")
    from edubiped.render import headless

    reason = headless.offscreen_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    env = BipedEnv(render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.ndim == 3 and first.shape[2] == 3 and first.dtype == np.uint8
    assert first.std() > 5  # not a blank image
    for _ in range(20):
        env.step(np.ones(14))
    assert np.mean(np.any(env.render() != first, axis=2)) > 0.001  # the biped moved
    env.close()


def test_observation_entries_mean_what_the_table_says():
    from edubiped.envs import OBSERVATION_SLICES as part

    env = BipedEnv(config={"target_velocity": 0.7, "reset_noise": 0.0})
    obs, info = env.reset(seed=0)
    for _ in range(5):
        obs, _, _, _, info = env.step(np.zeros(14))
    assert obs[part["pelvis_height"]][0] == pytest.approx(info["pelvis_position"][2], abs=1e-6)
    assert obs[part["pelvis_lateral"]][0] == pytest.approx(info["pelvis_position"][1], abs=1e-6)
    assert np.allclose(obs[part["heading"]], [1.0, 0.0], atol=1e-3)
    assert np.allclose(obs[part["pelvis_gravity"]], [0.0, 0.0, -1.0], atol=0.05)
    assert np.allclose(obs[part["torso_gravity"]], [0.0, 0.0, -1.0], atol=0.05)
    feet = obs[part["body_position"]].reshape(7, 3)[[3, 6]]  # foot_left, foot_right
    assert np.all(feet[:, 2] < -0.8) and feet[0, 1] > 0 > feet[1, 1]  # below the pelvis, left is +y
    assert np.all(np.abs(obs[part["joint_rotation"]]) <= 1.0)
    assert obs[part["target_velocity"]][0] == pytest.approx(0.7)
    contact = obs[part["ground_contact"]]
    assert list(contact) == [0, 0, 0, 0, 1, 0, 0, 1]  # only the feet (pelvis first, table order)


def test_the_shipped_walk_policy_walks():
    """The policy in edubiped/policies/walk.pt keeps walking on the present physics (a regression test:
    a change to the solver, the biped or the observation that breaks it fails here). One 10 s episode
    is enough where no fall is chaotic: the walk survives 20 s on 10 of 10 seeds on an Intel Xeon and
    on an AMD EPYC, so another CPU's last bits change its trajectory, not its verdict."""
    from edubiped import pretrained
    from edubiped.rl.checkpoints import load_policy, shipped_policy_path

    path = shipped_policy_path("walk")
    assert path is not None, "edubiped/policies/walk.pt is missing"
    policy = load_policy(str(path))
    env = BipedEnv(skill="walk", config=pretrained.env_config(policy))
    obs, info = env.reset(seed=0)
    start = info["pelvis_position"].copy()
    steps = int(round(10.0 / env.control_dt))
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(policy.act(obs, deterministic=True))
        assert not terminated, f"fell after {info['time']:.1f} s"
    speed = (info["pelvis_position"][0] - start[0]) / (steps * env.control_dt)
    assert speed > 0.5


def test_a_blown_up_simulation_is_reset_and_never_shown_as_nan():
    env = BipedVecEnv(2)
    env.reset(seed=0)
    env.step(np.zeros((2, 14)))
    env.scene.v[0, 0] = 1e6  # agent 0's pelvis spins absurdly fast: its physics blows up
    obs, reward, terminated, truncated, info = env.step(np.zeros((2, 14)))
    assert info["unstable"][0] and not info["unstable"][1]
    assert truncated[0] and not terminated[0] and reward[0] == 0.0
    assert info["_final_obs"][0] and np.all(np.isfinite(info["final_obs"][0]))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    assert all(value[0] == 0.0 for value in info["reward_terms"].values())
    obs, reward, *_ = env.step(np.zeros((2, 14)))  # agent 0 carries on from a fresh reset
    assert np.all(np.isfinite(obs)) and env.scene.status[0] == 0


def _trajectory(threads=None, agents=4):
    """30 random decisions of ``agents`` agents with random pushes: observations and rewards."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(threads or before)
    try:
        env = BipedVecEnv(agents, config={"push_force": 300.0, "push_interval": 0.2})
        obs, _ = env.reset(seed=1)
        rng = np.random.default_rng(0)
        observations, rewards_ = [obs], []
        for _ in range(30):
            obs, reward, *_ = env.step(rng.uniform(-1, 1, (agents, 14)))
            observations.append(obs)
            rewards_.append(reward)
    finally:
        numba.set_num_threads(before)
    return np.array(observations), np.array(rewards_)


def test_the_number_of_threads_never_changes_a_trajectory():
    import numba

    # 16 agents: enough for the env's parallel kernel on several threads (fewer run on one)
    obs_one, rewards_one = _trajectory(threads=1, agents=16)
    obs_all, rewards_all = _trajectory(threads=numba.config.NUMBA_NUM_THREADS, agents=16)
    assert np.array_equal(obs_one, obs_all) and np.array_equal(rewards_one, rewards_all)


def test_the_env_runs_without_the_jit(tmp_path):
    code = ("import sys, numpy as np; sys.path.insert(0, {tests!r}); from test_env import _trajectory; "
            "np.savez({out!r}, *_trajectory())").format(tests=str(ROOT / "tests"), out=str(tmp_path / "t.npz"))
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    saved = np.load(tmp_path / "t.npz")
    obs, reward = _trajectory()
    assert np.allclose(saved["arr_0"], obs, rtol=0, atol=1e-5) and np.allclose(saved["arr_1"], reward, atol=1e-5)


def test_reward_compositions_by_name_and_the_paper_keeps_its_own():
    from edubiped.config import load_config
    from edubiped.envs.config import resolve_config

    assert resolve_config("walk")["reward"] == rewards.WALK and "phase_bonus" not in rewards.WALK
    assert resolve_config("walk", {"reward": "paper_walk"})["reward"] == rewards.PAPER_WALK
    assert load_config("paper")["env"]["reward"] == "paper_walk"
    assert {"air_time", "flight"} <= set(rewards.WALK) and rewards.PAPER_WALK["phase_bonus"] > 0
    with pytest.raises(ValueError, match=r"env.reward = 'jog' is not a reward composition; valid: walk, paper_walk, "
                                         r"stand, joystick, joystick_tracking, upright_stand or a table"):
        resolve_config("walk", {"reward": "jog"})
