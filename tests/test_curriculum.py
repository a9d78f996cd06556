"""The Balance Assistant curriculum: the milestone rule and the controllers on synthetic episode
streams, the assistant's forces on the real biped, the monitor, bad tables, and resume."""
import csv

import numpy as np
import pytest
import torch
from click.testing import CliRunner

import physics
from curriculum import (BalanceAssistant, Curriculum, CurriculumError, CurriculumMonitor,
                        GlobalCurriculumController)
from edubiped import biped
from edubiped.cli import main
from edubiped.config import ConfigError, load_config
from edubiped.envs import BipedVecEnv
from edubiped.rl.checkpoints import load_checkpoint, policy_state

TABLE = {"enabled": True, "lessons": [1.0, 0.5, 0.0], "milestone_time": 10.0, "milestone_count": 2,
         "advance_factor": 1.5, "reward_ratio": 0.8, "progress_mix": 0.0}


def controller(n=1, **changes):
    return GlobalCurriculumController(Curriculum(dict(TABLE, **changes)), n)


def test_milestones_reduce_the_assistance_step_by_step():
    g = controller(global_rule="independent")
    agent = g.agents[0]
    assert agent.scale == 1.0
    g.episode_ended(0, 9.9, 0.0, 50.0, 1.0)  # short of T: nothing
    assert agent.milestones == 0 and agent.scale == 1.0
    g.episode_ended(0, 10.0, 0.0, 50.0, 1.0)  # T reached: 1 of k = 2, half way to lesson 1's 0.5
    assert agent.milestones == 1 and agent.scale == pytest.approx(0.75)
    g.episode_ended(0, 12.0, 0.0, 50.0, 1.0)  # 2 of 2, but 12 s < z T = 15 s: no advance yet
    assert agent.milestones == 2 and agent.scale == pytest.approx(0.5) and agent.lesson == 0


def test_a_lesson_advances_only_when_time_and_reward_both_hold_and_er_updates():
    g = controller(global_rule="independent")
    agent = g.agents[0]
    for _ in range(2):
        g.episode_ended(0, 10.0, 0.0, 50.0, 1.0)
    changes = g.episode_ended(0, 15.0, 0.0, 100.0, 1.0)  # z T and no eR yet: advance, eR = 100
    assert agent.lesson == 1 and agent.expert_reward == 100.0 and agent.milestones == 0
    assert changes[0]["lesson"] == 1 and changes[0]["return"] == 100.0 and changes[0]["time"] == 15.0
    for _ in range(2):
        g.episode_ended(0, 10.0, 0.0, 100.0, 1.0)
    assert g.episode_ended(0, 20.0, 0.0, 79.0, 1.0) == []  # long enough, but R < L eR = 80
    assert agent.lesson == 1
    assert g.episode_ended(0, 14.0, 0.0, 90.0, 1.0) == []  # R enough, too short
    assert g.episode_ended(0, 16.0, 0.0, 90.0, 1.0)[0]["lesson"] == 2  # both: the last lesson
    assert agent.expert_reward == 90.0 and agent.scale == 0.0
    assert g.episode_ended(0, 100.0, 0.0, 1e3, 1.0) == []  # no lesson after the last


def test_averaging_over_episodes_ignores_one_lucky_episode():
    """n = 3: the advance criteria on the mean of the last 3 episodes (z T = 15 s here)."""
    for n, advanced in ((1, True), (3, False)):
        g = controller(global_rule="independent", episodes_averaged=n)
        for t in (10.0, 10.0, 2.0, 2.0, 2.0, 30.0):  # k milestones, three short, one long
            g.episode_ended(0, t, 0.0, 50.0, 1.0)
        assert (g.agents[0].lesson == 1) is advanced  # n = 1: the long one advances; n = 3: mean 11.3 s
    g.episode_ended(0, 20.0, 0.0, 50.0, 1.0)  # last three 2, 30, 20: mean 17.3 s
    assert g.agents[0].lesson == 1


def test_progress_mixes_time_alive_and_distance():
    c = Curriculum(dict(TABLE, progress_mix=0.5))
    assert c.progress(10.0, 5.0, 1.0) == pytest.approx(7.5)  # half time, half distance at 1 m/s
    assert c.progress(10.0, 5.0, 0.0) == 10.0  # standing: time alive only


def test_the_global_controller_keeps_the_agents_in_step():
    def ready(g, k):
        for t in (10.0, 10.0, 15.0):
            changes = g.episode_ended(k, t, 0.0, 50.0, 1.0)
        return changes

    g = controller(4, global_rule="majority")
    assert ready(g, 0) == [] and ready(g, 1) == []  # 2 of 4 ready: not a majority
    change = ready(g, 2)  # 3 of 4
    assert change[0]["agent"] == -1 and g.lessons().tolist() == [1, 1, 1, 1]
    assert all(a.milestones == 0 and not a.ready for a in g.agents)

    g = controller(4, global_rule="first")
    assert ready(g, 3)[0]["agent"] == -1 and g.lessons().tolist() == [1, 1, 1, 1]

    g = controller(4, global_rule="independent")
    ready(g, 3)
    assert g.lessons().tolist() == [0, 0, 0, 1]

    g = controller(2, global_rule="mean")
    for k in range(2):
        for _ in range(2):
            g.episode_ended(k, 10.0, 0.0, 50.0, 1.0)
    assert g.episode_ended(0, 20.0, 0.0, 50.0, 1.0)[0]["lesson"] == 1  # mean τ = (20 + 10)/2 >= 15


@pytest.mark.parametrize("table, words", [
    ({"milestone_time": 0}, ["curriculum.milestone_time", "(0, 3600]"]),
    ({"milestone_count": 0}, ["curriculum.milestone_count", "[1, 1000]"]),
    ({"advance_factor": 0.5}, ["curriculum.advance_factor", "[1, 100]"]),
    ({"reward_ratio": 1.5}, ["curriculum.reward_ratio", "(0, 1]"]),
    ({"reward_ratio": 0}, ["curriculum.reward_ratio", "(0, 1]"]),
    ({"lessons": [1.0, 0.5]}, ["curriculum.lessons", "the last 0"]),
    ({"lessons": [0.5, 1.0, 0.0]}, ["curriculum.lessons", "non-increasing"]),
    ({"balance_stiffness": "strong"}, ["curriculum.balance_stiffness", "wrong type"]),
    ({"gains": 3}, ["unknown key curriculum.gains", "balance_stiffness"]),
    ({"global_rule": "vote"}, ["curriculum.global_rule", "majority"]),
])
def test_bad_tables_are_one_line_errors_naming_the_key(table, words):
    with pytest.raises(CurriculumError) as info:
        Curriculum(table)
    for word in words:
        assert word in str(info.value)
    with pytest.raises(ConfigError) as info:  # the same check before training, from --set
        load_config("walk", [f"curriculum.{key}={value!r}".replace("'", '"') for key, value in table.items()])
    assert "\n" not in str(info.value) and words[0].split()[-1] in str(info.value)


@pytest.fixture(scope="module")
def model():
    return biped.build()


def assisted_scene(model, q_changes=None, v_changes=None, target=1.0, scale=1.0, table=None):
    scene = physics.make_scene(model, 1)
    scene.q[0] = biped.ready_stance(model)
    for index, value in (q_changes or {}).items():
        scene.q[0, index] = value
    for index, value in (v_changes or {}).items():
        scene.v[0, index] = value
    assistant = BalanceAssistant(model, scene, Curriculum({"enabled": True, **(table or {})}))
    assistant.set_forces(np.array([scale]), np.array([target]))
    physics.step(model, scene, 0.005, 1)
    return assistant.applied[0]  # world torque (3), force (3)


def test_the_forces_point_the_right_way_on_the_biped(model):
    tilt = 0.2  # rad of roll about x: q[3:7] = (cos ½θ, sin ½θ, 0, 0); negative θ tilts the pelvis left (+y)
    wrench = assisted_scene(model, {3: np.cos(-tilt / 2), 4: np.sin(-tilt / 2)})
    assert wrench[0] > 0.0  # tilting left: the balancing torque rolls it back to the right
    assert assisted_scene(model, {1: 0.3})[4] < 0.0  # off the path to the left (+y): pushed right
    assert assisted_scene(model, target=1.0)[3] > 0.0  # at rest, slower than 1 m/s: pushed forward
    assert assisted_scene(model, v_changes={3: 2.0}, target=1.0)[3] < 0.0  # faster: braked
    assert assisted_scene(model, v_changes={3: 0.5}, target=0.0)[3] < 0.0  # standing: brought to rest
    assert np.linalg.norm(assisted_scene(model, {1: 0.3}, scale=0.0)) == 0.0  # the last lesson: nothing


def test_the_safety_net_lets_small_tilts_be_and_catches_large_ones(model):
    from curriculum.assistant import root_rotation, safety_net_targets

    net = {"balance_dead_zone": 10.0, "heading_stiffness": 0.0}
    for tilt_degrees, caught in ((5.0, False), (20.0, True)):
        tilt = np.radians(tilt_degrees)  # rolled toward +y (left), as in the test above
        wrench = assisted_scene(model, {3: np.cos(-tilt / 2), 4: np.sin(-tilt / 2)}, table=net)
        assert (wrench[0] > 0.0) if caught else np.allclose(wrench[:3], 0.0), (tilt_degrees, wrench)
    # the target is the nearest pose at the zone's edge: 20 degrees of pitch brought back to 10
    q = np.zeros((2, 7))
    q[:, 3:7] = [[np.cos(np.radians(10.0)), 0.0, np.sin(np.radians(10.0)), 0.0], [1.0, 0.0, 0.0, 0.0]]
    R = root_rotation(q)
    target, outside = safety_net_targets(R, np.radians(10.0))
    assert outside.tolist() == [True, False]
    assert np.degrees(np.arccos(target[0, 2, 2])) == pytest.approx(10.0)
    assert np.allclose(target[1], R[1]) and np.allclose(target[0] @ target[0].T, np.eye(3))
    with pytest.raises(CurriculumError, match="heading_stiffness = 0"):
        Curriculum({"balance_dead_zone": 10.0})


def test_the_assistant_is_bounded_and_per_substep(model):
    wrench = assisted_scene(model, {1: 5.0}, v_changes={3: -5.0})  # far off the path, running backwards
    assert np.linalg.norm(wrench[3:]) == pytest.approx(300.0)  # max_force
    scene = physics.make_scene(model, 1)
    assert scene.servo_body[0] == -1  # no assistant: no servo


def test_the_monitor_writes_one_row_per_change(tmp_path):
    c = Curriculum(TABLE)
    monitor = CurriculumMonitor(tmp_path / "curriculum.csv", c)
    g = GlobalCurriculumController(c, 1)
    for t in (10.0, 10.0, 15.0):
        changes = g.episode_ended(0, t, 3.0, 42.0, 1.0)
    monitor.record(12345, "walk", changes[0])
    rows = list(csv.DictReader(open(tmp_path / "curriculum.csv")))
    assert len(rows) == 1 and rows[0]["env_step"] == "12345" and rows[0]["lesson"] == "1"
    assert float(rows[0]["scale"]) == 0.5 and float(rows[0]["balance_stiffness"]) == 0.5 * c.gains["balance_stiffness"]
    assert float(rows[0]["time"]) == 15.0 and float(rows[0]["return"]) == 42.0
    assert CurriculumMonitor(tmp_path / "curriculum.csv", c).load(up_to_env_step=100).rows == []


def test_the_env_hands_the_agents_scales_to_the_assistant():
    env = BipedVecEnv(2, curriculum=Curriculum({"enabled": True}))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros((2, 14)))
    assert info["assist_scale"].tolist() == [1.0, 1.0] and env.scene.servo_body.tolist() == [0, 0]
    assert np.abs(info["assist_wrench"]).max() > 0.0
    plain = BipedVecEnv(2)
    plain.reset(seed=0)
    assert "assist_scale" not in plain.step(np.zeros((2, 14)))[4] and plain.scene.servo_body.tolist() == [-1, -1]


SMALL = ["--set", "ppo.buffer_size=512", "--set", "ppo.batch_size=256", "--set", "ppo.num_layers=1",
         "--set", "ppo.hidden_units=16", "--set", "run.torch_threads=1", "--set", "env.num_agents=4",
         "--set", "ppo.learning_rate_schedule=constant", "--set", "ppo.log_std_schedule=learned",
         "--set", "curriculum.milestone_time=0.2",
         "--set", "curriculum.milestone_count=1", "--set", "curriculum.advance_factor=1.0",
         # short episodes, progress by time alive: the shipped help keeps every agent up for the
         # whole 30 s episode, and lessons change only when episodes end
         "--set", "env.episode_steps=20", "--set", "curriculum.progress_mix=0.0"]


def test_resume_keeps_the_lesson_milestones_and_expert_reward(tmp_path):
    runner = CliRunner()

    def train(run_id, *args):
        result = runner.invoke(main, ["train", "walk", "--results-dir", str(tmp_path), "--run-id", run_id, *SMALL,
                                      *args], catch_exceptions=False)
        assert result.exit_code == 0, result.output
        return result

    out = train("straight", "--max-steps", "2048")
    assert "lesson" in out.output and "assist" in out.output
    train("cut", "--max-steps", "1024")
    half = load_checkpoint(tmp_path / "cut" / "checkpoints" / "latest.pt")["env_state"]["curriculum"]
    assert any(agent["lesson"] > 0 for agent in half["agents"])  # lessons did change before the cut
    train("cut", "--resume", "--max-steps", "2048")
    a = load_checkpoint(tmp_path / "straight" / "checkpoints" / "latest.pt")
    b = load_checkpoint(tmp_path / "cut" / "checkpoints" / "latest.pt")
    assert a["env_state"]["curriculum"] == b["env_state"]["curriculum"]
    for key, value in policy_state(a)["model"].items():
        assert torch.equal(value, policy_state(b)["model"][key]), key
    assert (tmp_path / "straight" / "curriculum.csv").read_text() == (tmp_path / "cut" / "curriculum.csv").read_text()
    assert (tmp_path / "straight" / "plots" / "curriculum.png").exists()


def test_curriculum_off_and_evaluate_unassisted(tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, ["train", "walk", "--results-dir", str(tmp_path), "--run-id", "off", *SMALL,
                                  "--max-steps", "512", "--set", "curriculum.enabled=false"])
    assert result.exit_code == 0 and "lesson" not in result.output
    assert not (tmp_path / "off" / "curriculum.csv").exists()
    result = runner.invoke(main, ["evaluate", "off", "--results-dir", str(tmp_path), "--episodes", "2"])
    assert result.exit_code == 0 and "unassisted" in result.output


def test_the_key_table_matches_the_docs():
    from pathlib import Path

    from curriculum.lessons import key_table

    assert key_table() in (Path(__file__).resolve().parents[1] / "docs" / "curriculum.md").read_text()


def test_the_single_env_reports_the_assistant_for_the_viewer():
    from edubiped.envs import BipedEnv

    env = BipedEnv(curriculum=Curriculum({"enabled": True}))
    env.reset(seed=0)
    info = env.step(np.zeros(14))[4]
    assert info["assist_points"].shape == (1, 3) and info["assist_forces"][0, 0] > 0.0  # at rest: pushed forward
    assert "assist_forces" not in BipedEnv().reset(seed=0)[1]


def test_unassisted_episodes_have_no_help_count_for_nothing_and_come_at_their_share():
    from curriculum.controllers import unassisted_episode

    draws = [unassisted_episode(0.3, k, e, help_seconds=10.0) for k in range(20) for e in range(200)]
    assert abs(np.mean([alone for alone, _ in draws]) - 0.3) < 0.03  # 4,000 draws: 3 std is 0.022
    assert draws == [unassisted_episode(0.3, k, e, help_seconds=10.0) for k in range(20) for e in range(200)]
    ends = [until for alone, until in draws if alone]
    assert all(0.0 <= until <= 10.0 for until in ends) and abs(np.mean(ends) - 5.0) < 0.5  # uniform in [0, H]
    assert all(until == np.inf for alone, until in draws if not alone)
    assert not any(unassisted_episode(0.0, k, e)[0] for k in range(5) for e in range(50))

    c = Curriculum({"enabled": True, "lessons": [1.0, 0.0], "milestone_time": 1.0, "milestone_count": 2,
                    "unassisted_share": 0.5, "global_rule": "independent"})
    g = GlobalCurriculumController(c, 1)
    agent = g.agents[0]
    seen = []
    for _ in range(12):  # every episode long enough for a milestone: only the helped ones count
        helped, before = g.helped(0), agent.milestones
        assert g.scales()[0] == (c.scale(agent.lesson, agent.milestones) if helped else 0.0)
        g.episode_ended(0, 5.0, 5.0, 1.0, 1.0)
        seen.append(helped)
        if agent.lesson == 0:
            assert agent.milestones == before + (1 if helped else 0)
    assert 0 < sum(seen) < len(seen)  # both kinds came up
    again = GlobalCurriculumController(c, 1)
    again.load_state_dict(g.state_dict())
    assert again.helped(0) == g.helped(0) and again.state_dict()["episodes"] == [12]
    assert again.scales()[0] == g.scales()[0]


def test_an_unhelped_episode_keeps_its_help_until_its_time_then_none():
    c = Curriculum({"enabled": True, "unassisted_share": 0.5, "unassisted_help_seconds": 10.0})
    g = GlobalCurriculumController(c, 64)
    until = np.array(g.state_dict()["help_until"])
    alone = np.isfinite(until)
    assert 0 < alone.sum() < 64
    for t in (0.0, 2.5, 5.0, 9.9):
        scales = g.scales(np.full(64, t))
        assert np.all(scales[~alone] == 1.0) and np.all(scales[alone] == np.where(t < until[alone], 1.0, 0.0))


def test_the_env_gives_an_unhelped_episode_no_servo():
    from edubiped.envs import BipedVecEnv

    def wrench(share):
        table = {"enabled": True, "unassisted_share": share, "milestone_time": 3600.0}
        env = BipedVecEnv(4, skill="walk", curriculum=Curriculum(table))
        env.reset(seed=0)
        info = env.step(np.zeros((4, env.single_action_space.shape[0])))[-1]
        return np.abs(info["assist_wrench"]).sum(axis=1), info["assist_scale"]

    helped, scale = wrench(0.0)
    assert np.all(helped > 0.0) and np.all(scale == 1.0)
    alone, scale = wrench(1.0)
    assert np.all(alone == 0.0) and np.all(scale == 0.0)


def test_pitch_share_scales_the_balancing_gains_about_pitch_only():
    from edubiped.envs import BipedVecEnv

    gains = {}
    for share in (1.0, 0.25, 0.0):
        env = BipedVecEnv(1, skill="walk", curriculum=Curriculum({"enabled": True, "pitch_share": share}))
        env.reset(seed=0)
        env.step(np.zeros((1, env.single_action_space.shape[0])))
        gains[share] = env.scene.servo_stiffness[0, :2].copy(), env.scene.servo_damping[0, :2].copy()
    for share, (stiffness, damping) in gains.items():
        assert stiffness[0] == gains[1.0][0][0] and damping[0] == gains[1.0][1][0]  # roll: unchanged
        assert np.isclose(stiffness[1], share * gains[1.0][0][1]) and np.isclose(damping[1], share * gains[1.0][1][1])


def test_the_help_cost_takes_the_help_used_from_the_reward_and_the_return():
    def step(help_cost, v_forward=0.0):
        env = BipedVecEnv(2, skill="walk", curriculum=Curriculum({"enabled": True, "help_cost": help_cost}))
        env.reset(seed=0)
        env.scene.v[1, 3] = v_forward  # agent 1 already moving (body-frame forward velocity)
        _, reward, _, _, info = env.step(np.zeros((2, 14)))
        return reward, info, env.assistant.help_used(info["assist_scale"]), info["episode"]["r"]

    free, free_info, used, _ = step(0.0)
    charged, info, used_charged, returns = step(2.0)
    assert "help" not in free_info["reward_terms"]
    assert np.all(used > 0.0) and np.all(used <= 1.0)  # at rest and slower than 1 m/s: pushed forward
    assert np.allclose(info["reward_terms"]["help"], -2.0 * used_charged)
    assert np.allclose(charged, free - 2.0 * used_charged, atol=1e-5)  # float32 rewards
    assert np.allclose(returns, charged, atol=1e-5)  # the first decision: the return is its reward
    # moving at the target speed, the forward push is not needed: less help used
    assert step(0.0, v_forward=1.0)[2][1] < used[1]


def test_weight_support_lifts_a_share_of_the_weight_scaled_by_the_lesson():
    off = {key: 0.0 for key in ("balance_stiffness", "balance_damping", "heading_stiffness", "heading_damping",
                                "lateral_stiffness", "lateral_damping", "propel_damping", "brake_damping")}
    lifted = {}
    for scale in (1.0, 0.5):
        table = dict(off, enabled=True, weight_support=0.4, lessons=[scale, 0.0], milestone_time=3600.0)
        env = BipedVecEnv(1, skill="walk", curriculum=Curriculum(table))
        env.reset(seed=0)
        info = env.step(np.zeros((1, 14)))[-1]
        lifted[scale] = info["assist_wrench"][0]
    weight = env.model.total_mass() * 9.81
    assert lifted[1.0][5] == pytest.approx(0.4 * weight, rel=0.01)  # up, a constant force: the spring hardly moves
    assert lifted[0.5][5] == pytest.approx(0.2 * weight, rel=0.01)
    assert np.allclose(lifted[1.0][:5], 0.0, atol=1e-6)  # nothing else


def test_with_two_skills_each_agent_pays_its_own_skills_help_cost():
    curricula = {"walk": Curriculum({"enabled": True, "help_cost": 1.0}),
                 "stand": Curriculum({"enabled": True, "help_cost": 0.0})}
    env = BipedVecEnv(2, skills=("walk", "stand"), curriculum=curricula)
    env.reset(seed=0)
    env.set_skill([0], "walk")
    env.set_skill([1], "stand")
    info = env.step(np.zeros((2, 14)))[-1]
    assert info["reward_terms"]["help"][0] < 0.0  # walking, pushed toward 1 m/s: charged
    assert info["reward_terms"]["help"][1] == 0.0  # standing: its curriculum charges nothing


def test_intermittent_help_is_whole_in_a_share_of_the_windows_and_drawn_the_same_again():
    g = controller(64, help_windows=0.5, lessons=[0.3, 0.0], milestone_time=3600.0)
    times = np.arange(0.0, 20.0, 0.03)
    seen = np.array([g.scales(np.full(64, t)) for t in times])  # (decisions, agents)
    assert set(np.unique(seen)) == {0.0, 1.0}  # whole or none
    assert 0.25 < seen.mean() < 0.35  # in about s = 0.3 of the windows
    same_window = np.floor(times / 0.5)
    assert all(np.all(seen[same_window == w] == seen[same_window == w][0]) for w in np.unique(same_window))
    again = GlobalCurriculumController(g.curriculum, 64)
    again.load_state_dict(g.state_dict())
    assert np.array_equal(again.scales(np.full(64, 7.2)), g.scales(np.full(64, 7.2)))
    last = controller(4, help_windows=0.5, lessons=[0.0])
    assert np.all(last.scales(np.full(4, 1.0)) == 0.0)  # the last lesson: none


def test_the_forward_speed_the_assistant_reads_is_row_0_of_the_root_rotation_times_its_velocity():
    from curriculum.assistant import root_heading_and_velocity, root_rotation

    rng = np.random.default_rng(0)
    q, v = rng.normal(size=(32, 7)), rng.normal(size=(32, 6))
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    forward, height = root_heading_and_velocity(q, v)
    assert np.allclose(forward, np.einsum("ij,ij->i", root_rotation(q)[:, 0], v[:, 3:6]), atol=1e-12)
    assert np.array_equal(height, q[:, 2])
