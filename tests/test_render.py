"""Rendering: off-screen frames of a synthetic stick figure, recording, HUD, keys, errors.

Tests that draw need off-screen OpenGL; they skip (with the one-line reason) where the probe in
edubiped.render.headless says it is missing. The rest run everywhere.
"""
import signal
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

from edubiped.render import headless
from edubiped.render.headless import RenderUnavailable
from edubiped.render.player import PlayerControls, hud_from_info, key_table_text
from edubiped.render.recorder import Recorder, check_video_path, pad_to_multiple
from edubiped.render.scene import format_hud
from edubiped.render.synthetic import stick_figure_poses, stick_figure_shapes
from extras import require, require_offscreen_rendering

SIZE = (320, 240)  # small frames keep these tests fast; both sides divisible by 16


@pytest.fixture(scope="module")
def gl():
    require_offscreen_rendering()


@pytest.fixture(scope="module")
def scene(gl):
    from edubiped.render.scene import SceneRenderer

    shape_type, shape_size, shape_body, body_names = stick_figure_shapes()
    renderer = SceneRenderer(shape_type, shape_size, shape_body, body_names, window_size=SIZE)
    yield renderer
    renderer.close()


def draw(scene, shift_x=0.0, **overlays):
    """A frame with the figure shifted along x while the camera stays aimed at the origin."""
    rotation, position = stick_figure_poses()
    position = position + np.array([shift_x, 0.0, 0.0])
    scene._camera_focus = None  # re-aim the camera instantly, no smoothing between tests
    scene.update(rotation, position, root_position=np.array([0.0, 0.0, 0.98]), **overlays)
    return scene.frame().astype(int)


def changed_fraction(a, b):
    return np.mean(np.any(a != b, axis=2))


# ----- frames ---------------------------------------------------------------------------------------
def test_frame_shows_the_figure_against_the_background(scene):
    with_figure = draw(scene)
    assert with_figure.shape == (SIZE[1], SIZE[0], 3)
    assert with_figure.std() > 10, "the frame is blank"
    without_figure = draw(scene, shift_x=500.0)  # figure far out of view
    assert changed_fraction(with_figure, without_figure) > 0.02


def test_moving_the_figure_changes_the_frame(scene):
    assert changed_fraction(draw(scene), draw(scene, shift_x=0.3)) > 0.005


def test_force_arrows_are_drawn_and_can_be_hidden(scene):
    plain = draw(scene)
    arrows = dict(contact_points=np.array([[0.04, 0.1, 0.0]]), contact_forces=np.array([[0.0, 0.0, 600.0]]),
                  target_velocity=np.array([1.0, 0.0, 0.0]))
    assert changed_fraction(plain, draw(scene, **arrows)) > 0.002
    scene.set_overlay_visible("contacts", False)
    scene.set_overlay_visible("target", False)
    try:
        assert changed_fraction(plain, draw(scene, **arrows)) == 0.0
    finally:
        scene.set_overlay_visible("contacts", True)
        scene.set_overlay_visible("target", True)


def test_hud_text_updates(scene):
    scene.set_hud({"skill": "walk", "target_speed": 1.0, "speed": 0.5, "lesson": 1, "time": 0.0})
    first = draw(scene)
    assert "speed: 0.50 m/s" in scene.hud_text
    assert scene.hud_actor.GetText(2) == scene.hud_text  # 2 = vtkCornerAnnotation.UpperLeft
    scene.set_hud({"skill": "stand", "target_speed": 0.0, "speed": 0.05, "lesson": 3, "time": 12.5})
    second = draw(scene)
    assert "lesson: 3" in scene.hud_text and "time: 12.50 s" in scene.hud_text
    top_left = (slice(0, SIZE[1] // 3), slice(0, SIZE[0] // 2))
    assert changed_fraction(first[top_left], second[top_left]) > 0.001


def test_several_agents_side_by_side(gl):
    from edubiped.render.scene import SceneRenderer

    shape_type, shape_size, shape_body, _ = stick_figure_shapes()
    rotation, position = stick_figure_poses()
    with SceneRenderer(shape_type, shape_size, shape_body, num_agents=3, window_size=SIZE) as three:
        three.update(np.stack([rotation] * 3), np.stack([position] * 3), np.stack([position[0]] * 3))
        frame = three.frame()
        assert frame.std() > 10
        with pytest.raises(ValueError, match="3 agents"):
            three.update(rotation, position, position[0])  # one agent's poses for a three-agent scene


# ----- recording ------------------------------------------------------------------------------------
@pytest.mark.parametrize("extension", [".mp4", ".gif"])
def test_recording_has_every_frame_and_reads_back(scene, tmp_path, extension):
    imageio = require("imageio.v2")
    path = tmp_path / f"clip{extension}"
    with Recorder(path, fps=10) as recorder:
        for i in range(12):
            recorder.add(draw(scene, shift_x=0.05 * i).astype(np.uint8))
    assert path.exists() and not list(tmp_path.glob(".*partial*")), "the temporary file was not renamed"
    frames = [frame for frame in imageio.get_reader(path)]  # not list(): the MP4 reader's len() is inf
    assert len(frames) == 12
    assert frames[0].shape[:2] == (SIZE[1], SIZE[0])
    if extension == ".mp4":
        assert imageio.get_reader(path).get_meta_data()["fps"] == pytest.approx(10.0)


def test_an_aborted_recording_leaves_no_file(tmp_path):
    require("imageio_ffmpeg")
    path = tmp_path / "clip.mp4"
    with pytest.raises(KeyboardInterrupt):
        with Recorder(path, fps=10) as recorder:
            recorder.add(np.zeros((32, 32, 3), np.uint8))
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_unsupported_extension_is_a_one_line_error(tmp_path):
    with pytest.raises(ValueError) as error:
        Recorder(tmp_path / "clip.avi", fps=30)
    message = str(error.value)
    assert "\n" not in message and "'.avi'" in message and ".mp4" in message and ".gif" in message
    with pytest.raises(ValueError, match="none"):
        check_video_path("clip")


def test_frames_are_padded_to_multiples_of_16():
    padded = pad_to_multiple(np.zeros((100, 50, 3), np.uint8))
    assert padded.shape == (112, 64, 3)


# ----- the headless probe ---------------------------------------------------------------------------
def test_render_unavailable_is_one_line():
    error = RenderUnavailable("no GL\nat all\n  install things")
    assert str(error) == "no GL at all install things"
    assert isinstance(error, RuntimeError)


def test_missing_gl_libraries_name_the_debian_packages(monkeypatch):
    require("pyvista")
    monkeypatch.setattr(headless, "_checked_backend", None)
    monkeypatch.setattr(headless.ctypes.util, "find_library", lambda name: None)
    for variable in ("DISPLAY", "WAYLAND_DISPLAY", "VTK_DEFAULT_OPENGL_WINDOW", "EDUBIPED_SKIP_GL_PROBE"):
        monkeypatch.delenv(variable, raising=False)
    with pytest.raises(RenderUnavailable) as error:
        headless.ensure_offscreen_rendering()
    assert "\n" not in str(error.value) and "apt-get install libegl1 libgl1-mesa-dri" in str(error.value)


def test_a_crashing_probe_becomes_render_unavailable_not_a_segfault(monkeypatch):
    require("pyvista")
    monkeypatch.setattr(headless, "_checked_backend", None)
    monkeypatch.setattr(headless, "_PROBE_SCRIPT", "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)")
    monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkOSOpenGLRenderWindow")
    monkeypatch.delenv("EDUBIPED_SKIP_GL_PROBE", raising=False)
    with pytest.raises(RenderUnavailable) as error:
        headless.ensure_offscreen_rendering()
    assert f"signal {int(signal.SIGSEGV)}" in str(error.value) and "\n" not in str(error.value)


# ----- player keys and HUD --------------------------------------------------------------------------
def test_player_keys_change_speed_skill_and_requests():
    controls = PlayerControls(target_speed=1.0, skill="walk", skills=("stand", "walk"))
    controls.press("Up")
    assert controls.target_speed == pytest.approx(1.1)
    for _ in range(20):
        controls.press("Down")
    assert controls.target_speed == 0.0  # never backwards
    controls.press("2")
    assert controls.skill == "walk"
    controls.press("Up")
    controls.press("1")
    assert controls.skill == "stand" and controls.target_speed == 0.0
    assert controls.press("space") and controls.paused
    controls.press("r")
    assert controls.reset_requested
    controls.press("p")
    first_push = controls.take_push()
    assert first_push is not None and abs(first_push[1]) > 0 and controls.take_push() is None
    controls.press("c")
    assert controls.overlays["contacts"] is False
    assert controls.press("w") is False  # not ours: VTK keeps its wireframe key


def test_key_table_lists_every_requested_key():
    table = key_table_text()
    for key in ("Up", "Down", "1..9", "space", "r", "p", "q / Esc"):
        assert key in table


def test_hud_formatting():
    hud = hud_from_info({"target_velocity": [1.0, 0.0, 0.0], "pelvis_velocity": [0.3, 0.4, 0.1],
                         "lesson": 2, "time": 1.0}, skill="walk")
    assert hud == {"skill": "walk", "target_speed": 1.0, "speed": pytest.approx(0.5), "lesson": 2, "time": 1.0}
    assert format_hud(hud).splitlines()[:3] == ["skill: walk", "target speed: 1.00 m/s", "speed: 0.50 m/s"]


# ----- play with an env that follows BipedEnv's interface -------------------------------------------
class StickFigureModel:
    def __init__(self):
        self.shape_type, self.shape_size, self.shape_body, self.body_names = stick_figure_shapes()


class StickFigureEnv(gymnasium.Env):
    """Walks the synthetic figure forward; ends after max_steps. Interface as edubiped.envs.BipedEnv."""

    control_dt = 0.1

    def __init__(self, render_mode=None, max_steps=50):
        self.model = StickFigureModel()
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (14,), np.float32)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (4,), np.float64)
        self.max_steps = max_steps
        self.target_speed = 1.0
        self.pushes = []
        self.time = 0.0

    @property
    def q(self):
        return np.array([self.target_speed * self.time, 0.0, 0.98, 1.0, 0.0, 0.0, 0.0])

    def shape_poses(self):
        return stick_figure_poses(self.time, speed=self.target_speed, swing=0.4)

    def set_target_speed(self, speed):
        self.target_speed = speed

    def push(self, force, duration):
        self.pushes.append((force, duration))

    def reset(self, seed=None, options=None):
        self.time, self.steps = 0.0, 0
        return np.zeros(4), {}

    def step(self, action):
        self.time += self.control_dt
        self.steps += 1
        info = {"pelvis_position": self.q[:3], "pelvis_velocity": np.array([self.target_speed, 0.0, 0.0]),
                "target_velocity": np.array([self.target_speed, 0.0, 0.0])}
        return np.zeros(4), 1.0, False, self.steps >= self.max_steps, info


class ZeroPolicy:
    def act(self, obs, deterministic=True):
        return np.zeros(14, np.float32)


def test_play_records_each_episode_for_the_requested_time(gl, tmp_path):
    imageio = require("imageio.v2")
    from edubiped.render.player import play

    path = tmp_path / "play.gif"
    summaries = play(lambda render_mode: StickFigureEnv(render_mode), ZeroPolicy(), episodes=2, seconds=0.5,
                     record=path, window_size=SIZE)
    assert [s["steps"] for s in summaries] == [5, 5]
    assert len([frame for frame in imageio.get_reader(path)]) == 10


def test_play_rejects_a_bad_extension_before_simulating():
    from edubiped.render.player import play

    def make_env(render_mode):
        raise AssertionError("should fail before building the env")

    with pytest.raises(ValueError, match="'.avi'"):
        play(make_env, ZeroPolicy(), record="out.avi")


def test_cli_play_help_shows_the_keys_and_rejects_bad_extensions():
    help_text = subprocess.run([sys.executable, "-m", "edubiped.cli", "play", "--help"],
                               capture_output=True, text=True, check=True).stdout
    assert "space" in help_text and "push the pelvis" in help_text
    bad = subprocess.run([sys.executable, "-m", "edubiped.cli", "play", "--headless", "--record", "x.avi"],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "'.avi'" in bad.stderr and "Traceback" not in bad.stderr


def test_live_viewer_without_a_display_says_how_to_record(monkeypatch):
    from edubiped.render.player import play

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RenderUnavailable) as error:
        play(lambda render_mode: StickFigureEnv(render_mode), ZeroPolicy())
    assert "\n" not in str(error.value) and "--record" in str(error.value)


def test_cli_records_a_demo_without_a_run(gl, tmp_path, monkeypatch):
    """`edubiped play --headless --record demo.mp4` with no RUN: zero-action policy, BipedEnv's interface."""
    import types

    from click.testing import CliRunner

    from edubiped.cli import main

    class FakeBipedEnv(StickFigureEnv):
        def __init__(self, skill="walk", config=None, render_mode=None):
            super().__init__(render_mode)
            self.skill = skill

    monkeypatch.setitem(sys.modules, "edubiped.envs", types.SimpleNamespace(BipedEnv=FakeBipedEnv))
    monkeypatch.setattr("edubiped.rl.checkpoints.shipped_policy_path", lambda skill: None)  # no shipped policy
    path = tmp_path / "demo.mp4"
    result = CliRunner().invoke(main, ["play", "--headless", "--record", str(path), "--seconds", "1",
                                       "--size", "320x240"])
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output and path.exists()


def test_missing_pyvista_or_imageio_is_one_line(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "pyvista", None)  # makes `import pyvista` fail
    with pytest.raises(RenderUnavailable, match=r"pip install 'edubiped\[render\]'") as error:
        headless.require_pyvista()
    assert "\n" not in str(error.value)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(RenderUnavailable, match="imageio_ffmpeg"):
        Recorder(tmp_path / "clip.mp4")


def test_play_with_a_missing_run_is_one_line(tmp_path):
    from click.testing import CliRunner

    from edubiped.cli import main

    result = CliRunner().invoke(main, ["play", str(tmp_path / "nosuchrun"), "--headless", "--record",
                                       str(tmp_path / "x.mp4")])
    assert result.exit_code == 1 and "no run or checkpoint" in result.output
    assert "Traceback" not in result.output
