"""`edubiped play` with several skills: the shipped multi-skill biped, a multi-skill run, the scripted
speed schedule of a headless recording, and force arrows that stay shorter than the biped.

Tests that draw need off-screen OpenGL and skip (with the one-line reason) where it is missing."""
import numpy as np
import pytest
from click.testing import CliRunner

from edubiped.cli import main
from edubiped.rl.training import train_run
from edubiped.render.player import (
    DEFAULT_SPEED_SCHEDULE, DRIVE_SCHEDULE, DRIVE_SCHEDULE_SECONDS, CommandSchedule, PlayerControls, apply_commands,
)
from edubiped.render.scene import FORCE_ARROW_BODY_WEIGHT_M, FORCE_ARROW_MAX_M, force_arrow_lengths, resultant_per_body
from extras import require, require_offscreen_rendering

TINY = ["env.num_agents=4", "ppo.buffer_size=128", "ppo.batch_size=64", "ppo.num_layers=1", "ppo.hidden_units=16",
        "ppo.max_steps=256", "run.threads=1", "curriculum.enabled=false"]
SIZE = "160x128"


@pytest.fixture(scope="module")
def gl():
    require_offscreen_rendering()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A multi-skill run (stand and walk) of one PPO update: 256 env steps."""
    from edubiped.config import load_config

    run = tmp_path_factory.mktemp("runs") / "tiny-multiskill"
    train_run(load_config("multiskill", TINY), run, echo=lambda line: None,
                                    stop_after_updates=1, make_plots_at_end=False)
    return run


def shipped(skills_that_ship):
    """A stand-in for checkpoints.shipped_policy_path where only ``skills_that_ship`` ship (each one
    the real walk.pt: stand.pt may not ship yet; these tests check what play does with them)."""
    from edubiped.rl.checkpoints import shipped_policy_path

    walk = shipped_policy_path("walk")
    if walk is None:
        pytest.skip("edubiped/policies/walk.pt does not ship in this checkout")
    return lambda skill: walk if skill in skills_that_ship else None


# ----- the command schedule -------------------------------------------------------------------------
def test_a_command_schedule_holds_each_command_from_its_time():
    schedule = CommandSchedule.parse("0:1.0, 5:0, 9:1.2:-0.5")
    assert [schedule.at(t) for t in (0.0, 4.99, 5.0, 8.9, 9.0, 100.0)] == [
        (1.0, 0.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (1.2, -0.5), (1.2, -0.5)]
    assert str(schedule) == "0:1,5:0,9:1.2:-0.5"
    assert schedule.next_change_text(6.0) == "next: 1.2 m/s, turn -0.5 rad/s at 9 s"
    assert schedule.next_change_text(9.5) == ""
    assert str(CommandSchedule.parse(DEFAULT_SPEED_SCHEDULE)) == "0:1,5:0,9:1"
    assert str(CommandSchedule.parse(DRIVE_SCHEDULE)).startswith("0:1,5:1:0.5,10:1.5,15:0.6:-0.5,20:0,24:1,")


@pytest.mark.parametrize("text, culprit", [
    ("fast", "'fast' is not TIME:SPEED[:TURN]"), ("0:1,5", "'5' is not TIME:SPEED"), ("0:1,5:x", "'5:x'"),
    ("1:1.0", "time 1 in '1:1.0' is out of order"), ("0:1,5:0,4:1", "time 4"), ("0:9", "speed 9"),
    ("0:-1", "speed -1"), ("0:nan", "'0:nan'"), ("", "'' is not TIME:SPEED"), ("0:1:2", "turn rate 2"),
    ("0:1:0:1", "'0:1:0:1' is not TIME:SPEED"),
])
@pytest.mark.parametrize("option", ["--commands", "--speeds"])
def test_a_bad_command_schedule_is_one_line_naming_it(text, culprit, option):
    result = CliRunner().invoke(main, ["play", "--headless", "--record", "x.gif", option, text])
    assert result.exit_code == 2, result.output
    error = [line for line in result.output.splitlines() if line.startswith("Error")]
    assert len(error) == 1 and option in error[0] and culprit in error[0], result.output
    assert "TIME:SPEED or TIME:SPEED:TURN" in error[0] and f"e.g. {DRIVE_SCHEDULE}" in error[0]
    assert "Traceback" not in result.output and isinstance(result.exception, SystemExit)


def test_speed_and_a_schedule_together_are_refused():
    result = CliRunner().invoke(main, ["play", "--headless", "--record", "x.gif", "--speed", "1", "--speeds", "0:1"])
    assert result.exit_code == 2 and "--speed and --speeds" in result.output
    result = CliRunner().invoke(main, ["play", "--headless", "--record", "x.gif", "--commands", "0:1",
                                       "--speeds", "0:1"])
    assert result.exit_code == 2 and "--commands and --speeds" in result.output


def test_the_arrow_keys_set_speed_and_turn_rate():
    controls = PlayerControls(target_speed=1.0)
    for key in ("Left", "Left", "Up", "Right", "Right", "Right"):
        assert controls.press(key)
    assert controls.target_speed == pytest.approx(1.1) and controls.turn_rate == pytest.approx(-0.1)
    for _ in range(30):
        controls.press("Left")
    assert controls.turn_rate == 1.0 and controls.speed_keys_used


def test_the_turn_axis_turns_only_an_env_that_turns():
    from edubiped.envs import BipedEnv

    for turn_rate, expected in ((None, 0.0), ([-0.7, 0.7], 0.4)):
        env = BipedEnv(config=dict(turn_rate=turn_rate) if turn_rate else None)
        env.reset(seed=0)
        controls = PlayerControls(target_speed=1.0, turn_rate=0.4)
        apply_commands(env, controls)
        _, _, _, _, info = env.step(np.zeros(14, np.float32))
        assert info.get("turn_rate", 0.0) == pytest.approx(expected)
        assert info["commanded_heading"] == pytest.approx(expected * env.control_dt)


# ----- the speed axis picks the skill ---------------------------------------------------------------
def test_the_speed_keys_stop_and_start_the_multiskill_biped():
    from edubiped.envs import BipedVecEnv
    from edubiped.envs.player_env import PlayerSkillEnv

    env = PlayerSkillEnv(BipedVecEnv(1, skill="walk", skills=("stand", "walk"), autoreset=False))
    env.reset(seed=0)
    controls = PlayerControls(target_speed=1.0, skill="walk", skills=env.skills)
    apply_commands(env, controls)
    assert env.skill == controls.skill == "walk" and env.observation()[env_target_slice()][0] == 1.0
    for _ in range(10):
        controls.press("Down")  # to 0: stand
    apply_commands(env, controls)
    assert env.skill == controls.skill == "stand" and env.observation()[env_target_slice()][0] == 0.0
    for _ in range(3):
        controls.press("Up")  # 0.3 m/s is above the stand threshold: walk, at walk's slowest 0.6 m/s
    apply_commands(env, controls)
    assert env.skill == "walk" and env.observation()[env_target_slice()][0] == pytest.approx(0.6)
    controls.press("1")
    apply_commands(env, controls)
    assert env.skill == "stand" and controls.target_speed == 0.0
    controls.press("2")  # the walk key walks, at 1 m/s
    apply_commands(env, controls)
    assert env.skill == "walk" and controls.target_speed == 1.0
    _, _, _, _, info = env.step(np.zeros(14))
    assert info["skill"] == "walk" and info["target_velocity"] == 1.0 and len(info["contact_points"]) > 0


def env_target_slice():
    from edubiped.envs import OBSERVATION_SLICES

    return OBSERVATION_SLICES["target_velocity"]


# ----- the CLI's choices (play itself replaced: nothing is drawn) ------------------------------------
def captured_play(monkeypatch):
    calls = []
    monkeypatch.setattr("edubiped.render.player.play", lambda make_env, policy, **kwargs: calls.append(
        dict(kwargs, make_env=make_env, policy=policy)) or [])
    return calls


def test_with_stand_and_walk_shipped_play_is_the_multiskill_biped_with_the_default_schedule(monkeypatch):
    from edubiped.envs.player_env import PlayerSkillEnv

    monkeypatch.setattr("edubiped.rl.checkpoints.shipped_policy_path", shipped({"stand", "walk"}))
    calls = captured_play(monkeypatch)
    result = CliRunner().invoke(main, ["play", "--headless", "--record", "demo.mp4"])
    assert result.exit_code == 0, result.output
    assert "shipped multi-skill biped" in result.output
    (call,) = calls
    assert set(call["policies_by_skill"]) == {"stand", "walk"} and call["skill"] == "walk"
    # the shipped walk turns: the drive around a course, its first 30 s
    assert str(call["schedule"]) == str(CommandSchedule.parse(DRIVE_SCHEDULE))
    assert call["seconds"] == DRIVE_SCHEDULE_SECONDS == 30.0
    env = call["make_env"](None)
    assert isinstance(env, PlayerSkillEnv) and env.skills == ("stand", "walk") and env.skill == "walk"
    # the episode is long enough for the whole schedule
    assert env._vec.config["episode_steps"] * env.control_dt >= DRIVE_SCHEDULE_SECONDS
    # the walk's commands as it was trained on them, the player's stick and pushes in place of the training's
    assert env._vec.turning and env._vec.skill_configs["walk"]["turn_rate"] == [-0.7, 0.7]
    assert env._vec.config["push_force"] == 0.0 and env._vec.config["command_interval"] == 0.0
    # --skill plays that skill's shipped policy alone, as before
    calls.clear()
    result = CliRunner().invoke(main, ["play", "--headless", "--record", "demo.mp4", "--skill", "walk"])
    assert result.exit_code == 0 and calls[0]["policies_by_skill"] is None and calls[0]["schedule"] is None


def test_with_only_walk_shipped_play_is_the_walk_policy_as_before(monkeypatch):
    monkeypatch.setattr("edubiped.rl.checkpoints.shipped_policy_path", shipped({"walk"}))
    calls = captured_play(monkeypatch)
    result = CliRunner().invoke(main, ["play", "--headless", "--record", "demo.mp4"])
    assert result.exit_code == 0, result.output
    assert "shipped walk policy" in result.output
    (call,) = calls
    assert call["policies_by_skill"] is None and call["schedule"] is None and call["seconds"] == 10.0
    assert call["policy"].metadata["skill"] == "walk"


def test_a_multiskill_run_plays_every_policy_with_the_run_env(tiny_run, monkeypatch):
    calls = captured_play(monkeypatch)
    result = CliRunner().invoke(main, ["play", str(tiny_run), "--headless", "--record", "x.gif", "--skill", "stand"])
    assert result.exit_code == 0, result.output
    (call,) = calls
    assert set(call["policies_by_skill"]) == {"stand", "walk"} and call["skill"] == "stand"
    assert call["policy"] is call["policies_by_skill"]["stand"]
    assert call["make_env"](None).skills == ("stand", "walk")
    bad = CliRunner().invoke(main, ["play", str(tiny_run), "--headless", "--record", "x.gif", "--skill", "run"])
    assert bad.exit_code == 2 and "'run' is not a skill of" in bad.output and "stand, walk" in bad.output


# ----- recorded: the schedule switches the skill at its times ----------------------------------------
def test_play_of_a_multiskill_run_records_and_switches_at_the_scheduled_times(gl, tiny_run, tmp_path, monkeypatch):
    imageio = require("imageio.v2")
    from edubiped.render.scene import SceneRenderer

    huds = []
    set_hud = SceneRenderer.set_hud
    monkeypatch.setattr(SceneRenderer, "set_hud", lambda self, hud: (huds.append(dict(hud)), set_hud(self, hud)))
    path = tmp_path / "switch.gif"
    result = CliRunner().invoke(main, ["play", str(tiny_run), "--headless", "--record", str(path), "--size", SIZE,
                                       "--speeds", "0:1.0,0.3:0,0.6:1.0", "--seconds", "0.9"])
    assert result.exit_code == 0, result.output
    assert "stand at 0.3 s, walk at 0.6 s" in result.output
    frames = [frame for frame in imageio.get_reader(path)]
    assert len(frames) == len(huds) == 30  # 0.9 s at 30 ms a decision
    dt = 0.03
    for hud in huds:  # a frame shows the step that ends at hud["time"]: the skill the schedule set at its start
        start = hud["time"] - dt
        expected = "stand" if 0.3 - 1e-6 <= start < 0.6 - 1e-6 else "walk"
        assert hud["skill"] == expected, hud
        assert hud["target_speed"] == (0.0 if expected == "stand" else 1.0)
        assert "speed" in hud
    assert [h["skill"] for h in huds].count("stand") == 10


def test_only_walk_shipped_records_a_short_clip(gl, tmp_path, monkeypatch):
    imageio = require("imageio.v2")
    monkeypatch.setattr("edubiped.rl.checkpoints.shipped_policy_path", shipped({"walk"}))
    path = tmp_path / "x.gif"
    result = CliRunner().invoke(main, ["play", "--headless", "--record", str(path), "--seconds", "1", "--size", SIZE])
    assert result.exit_code == 0, result.output
    assert "shipped walk policy" in result.output and "wrote" in result.output
    assert len([frame for frame in imageio.get_reader(path)]) == 34  # ceil(1 s / 30 ms)


# ----- force arrows ---------------------------------------------------------------------------------
def test_one_arrow_per_body_at_its_centre_of_pressure():
    shape_position = np.array([[0.0, 0.1, 0.03], [0.0, -0.1, 0.03], [0.0, 0.0, 1.0]])  # two feet, a pelvis
    points = np.array([[-0.1, 0.05, 0], [-0.1, 0.15, 0], [0.1, 0.05, 0], [0.1, 0.15, 0], [0.1, -0.1, 0]], float)
    forces = np.array([[0, 0, 100], [0, 0, 100], [0, 0, 300], [0, 0, 300], [5, 0, 200]], float)
    bodies, centres, resultants = resultant_per_body(points, forces, shape_position, np.array([7, 8, 0]))
    assert list(bodies) == [7, 8]
    assert np.allclose(resultants, [[0, 0, 800], [5, 0, 200]])
    assert np.allclose(centres[0], [0.05, 0.1, 0.0])  # weighted towards the toes, which carry 3/4
    assert np.allclose(centres[1], [0.1, -0.1, 0.0])


def test_force_arrows_scale_with_body_weight_and_are_capped():
    lengths = force_arrow_lengths(np.array([[0, 0, 600.0], [0, 0, 300.0], [0, 0, 6000.0], [0, 0, 0.0]]), 600.0)
    assert np.allclose(lengths, [FORCE_ARROW_BODY_WEIGHT_M, FORCE_ARROW_BODY_WEIGHT_M / 2, FORCE_ARROW_MAX_M, 0.0])


def test_a_standing_biped_s_contact_arrows_are_shorter_than_the_biped(gl):
    from edubiped.envs import BipedEnv
    from edubiped.render.player import EnvRenderer

    env = BipedEnv("stand")
    env.reset(seed=0)
    renderer = EnvRenderer(env, window_size=(160, 128))
    try:
        for _ in range(30):  # 0.9 s of the ready stance, settled on both feet
            _, _, terminated, _, info = env.step(np.zeros(14))
            assert not terminated
            renderer.draw(info)
        lengths = renderer.scene.arrow_lengths("contacts")
        rotation, position = env.shape_poses()
        height = position[:, 2].max()  # the highest shape centre: under the biped's height
        weight = env.model.total_mass() * 9.81
        total_force = np.linalg.norm(info["contact_forces"].sum(axis=0))
        mesh_height = renderer.scene.overlay_meshes["contacts"].bounds[5] - renderer.scene.overlay_meshes["contacts"].bounds[4]
    finally:
        renderer.close()
        env.close()
    assert total_force == pytest.approx(weight, rel=0.25)  # it stands: the feet carry its weight
    assert len(lengths) == 2  # one arrow per foot, not one per contact point
    assert lengths.sum() == pytest.approx(FORCE_ARROW_BODY_WEIGHT_M, rel=0.3)
    assert lengths.max() < 0.5 * height and mesh_height < 0.5 * height


def test_a_live_game_plays_on_past_the_training_time_limit():
    """Live, an episode ends at a fall or the player's r, not at the training's 30 s; a recording keeps
    its length (the default schedule's for the shipped pair)."""
    from edubiped import playing

    for skill in (None, "walk"):  # the shipped pair, the shipped walk alone
        live = playing.choose(skill=skill)
        env = live.make_env(None)
        assert live.episode_steps == playing.LIVE_EPISODE_STEPS == env.config["episode_steps"], skill
    recorded = playing.choose(recording=True)
    assert recorded.episode_steps is None and recorded.seconds == DRIVE_SCHEDULE_SECONDS  # the shipped walk turns
    assert recorded.make_env(None).config["episode_steps"] < playing.LIVE_EPISODE_STEPS
