"""Drive an environment and a policy on screen (the paper's "Player brain") or into a video file.

- :class:`EnvRenderer` turns a running ``BipedEnv`` into frames: it builds a :class:`SceneRenderer` from
  the env's model and, per call, reads ``env.shape_poses()`` and the step's ``info`` (HUD and overlays).
  The env's own ``render()`` uses it too.
- :class:`PlayerControls` is the keyboard state (target speed and turn rate, skill, pause, reset,
  push, overlays), plain Python so that it is testable without a window; :class:`CommandSchedule` a
  scripted sequence of commands for headless runs.
- :func:`play` runs episodes live or records them headless.
"""
import time

import numpy as np

from edubiped.render.recorder import Recorder, check_video_path
from edubiped.render.scene import SceneRenderer

SPEED_STEP = 0.1  # m/s per key press
MAX_SPEED = 3.0
TURN_STEP = 0.1  # rad/s per key press (Left: counter-clockwise seen from above)
MAX_TURN = 1.0  # rad/s
#: The target speed (m/s) a skill key sets for a skill that moves (stand sets 0).
SKILL_KEY_SPEED = {"stand": 0.0, "walk": 1.0}
#: What a headless recording of the multi-skill biped plays unless told otherwise (``--commands``):
#: walk 5 s at 1 m/s, stand 4 s, walk again; the recording lasts DEFAULT_SCHEDULE_SECONDS.
DEFAULT_SPEED_SCHEDULE = "0:1.0,5:0,9:1.0"
DEFAULT_SCHEDULE_SECONDS = 14.0
#: ... and for a walk that turns, a drive around a course: walk, turn left, speed up, slow down
#: turning right, stand, walk again, ... (TIME:SPEED[:TURN], s, m/s, rad/s): 60 s in the acceptance
#: (edubiped.pretrained, "drive"), its first DRIVE_SCHEDULE_SECONDS in a recording.
DRIVE_SCHEDULE = "0:1.0,5:1.0:0.5,10:1.5,15:0.6:-0.5,20:0,24:1.0,29:1.2:-0.4,34:0,38:0.8:0.3,44:1.4,50:0.5,55:1.0"
DRIVE_SCHEDULE_SECONDS = 30.0
PUSH_NEWTONS = 300.0  # horizontal push on the pelvis from the `p` key
PUSH_SECONDS = 0.1
DEFAULT_SKILLS = ("stand", "walk")

# (key as VTK names it, what it does). VTK and pyvista already use some of these keys; we take them over
# on purpose (see _take_over_keys): Up/Down zoom in pyvista (the mouse wheel still zooms), `r` resets
# the camera in VTK (the camera follows the biped anyway), `p` picks in VTK.
KEY_TABLE = (
    ("Up", "target speed +0.1 m/s"),
    ("Down", "target speed -0.1 m/s (near 0: stand)"),
    ("Left", "turn rate +0.1 rad/s (left; a walk that turns)"),
    ("Right", "turn rate -0.1 rad/s (right)"),
    ("1..9", "pick a skill (1 stand, 2 walk at 1 m/s)"),
    ("space", "pause / resume"),
    ("r", "reset the episode"),
    ("p", "push the pelvis sideways"),
    ("c", "contact force arrows on/off"),
    ("a", "assistant force arrows on/off"),
    ("g", "target velocity arrow on/off"),
    ("h", "this key table on/off"),
    ("q / Esc", "quit"),
)


def key_table_text():
    """The key table as aligned lines, for the screen and for `edubiped play --help`."""
    return "\n".join(f"{key:>8}  {action}" for key, action in KEY_TABLE)


class CommandSchedule:
    """Scripted commands for headless runs: ``CommandSchedule.parse("0:1.0,5:0,9:1.0:0.5")`` is 1 m/s
    from 0 s, 0 (stand) from 5 s, 1 m/s turning left at 0.5 rad/s from 9 s. ``at(t)`` is the
    (speed m/s, turn rate rad/s) at simulated time t (s): those of the last entry whose time is <= t."""

    def __init__(self, times, speeds, turns=None):
        self.times, self.speeds = tuple(float(t) for t in times), tuple(float(v) for v in speeds)
        self.turns = tuple(float(w) for w in turns) if turns is not None else (0.0,) * len(self.times)

    @classmethod
    def parse(cls, text):
        """From "TIME:SPEED[:TURN],...": times in s, increasing, the first 0; speeds in m/s in
        [0, MAX_SPEED]; turn rates in rad/s in [-MAX_TURN, MAX_TURN], 0 where not given. ValueError in
        one line naming the bad entry and what is valid."""
        valid = (f"valid: comma-separated TIME:SPEED or TIME:SPEED:TURN, times in s increasing from 0, speeds in "
                 f"m/s from 0 to {MAX_SPEED:g}, turn rates in rad/s from -{MAX_TURN:g} to {MAX_TURN:g}, e.g. "
                 f"{DRIVE_SCHEDULE}")
        times, speeds, turns = [], [], []
        for entry in str(text).split(","):
            fields = entry.strip().split(":")
            try:
                values = [float(field) for field in fields]
            except ValueError:
                values = []
            if len(fields) not in (2, 3) or len(values) != len(fields) or not np.isfinite(values).all():
                raise ValueError(f"{entry.strip()!r} is not TIME:SPEED[:TURN]; {valid}")
            time, speed, turn = values + [0.0] * (3 - len(values))
            if not 0.0 <= speed <= MAX_SPEED:
                raise ValueError(f"speed {speed:g} in {entry.strip()!r} is out of range; {valid}")
            if not -MAX_TURN <= turn <= MAX_TURN:
                raise ValueError(f"turn rate {turn:g} in {entry.strip()!r} is out of range; {valid}")
            if (not times and time != 0.0) or (times and time <= times[-1]):
                raise ValueError(f"time {time:g} in {entry.strip()!r} is out of order; {valid}")
            times.append(time)
            speeds.append(speed)
            turns.append(turn)
        return cls(times, speeds, turns)

    def at(self, time):
        index = max(int(np.searchsorted(self.times, time + 1e-9, side="right")) - 1, 0)
        return self.speeds[index], self.turns[index]

    def next_change_text(self, time):
        """"next: 0 m/s at 5 s" for the first change after time (s), or "" after the last."""
        later = [(t, v, w) for t, v, w in zip(self.times, self.speeds, self.turns) if t > time + 1e-9]
        if not later:
            return ""
        t, v, w = later[0]
        return f"next: {v:g} m/s{f', turn {w:g} rad/s' if w else ''} at {t:g} s"

    def __str__(self):
        return ",".join(f"{t:g}:{v:g}" + (f":{w:g}" if w else "") for t, v, w in zip(self.times, self.speeds, self.turns))


class PlayerControls:
    """What the keys have asked for; the play loop reads and clears it every control step.

    ``target_speed`` is the speed axis (m/s) and ``turn_rate`` the turn axis (rad/s, left positive);
    a skill key sets ``skill`` and ``skill_requested`` and
    moves the axis to the skill's speed (SKILL_KEY_SPEED: 0 for stand, 1 m/s for walk), so that an env
    whose axis picks the skill (``PlayerSkillEnv``) agrees with the key. ``speed_keys_used`` says that
    an arrow key was pressed (the live viewer then stops following a scripted schedule)."""

    def __init__(self, target_speed=0.0, skill="walk", skills=DEFAULT_SKILLS, turn_rate=0.0):
        self.target_speed = float(target_speed)
        self.turn_rate = float(turn_rate)
        self.skills = tuple(skills)
        self.skill = skill
        self.skill_requested = False
        self.speed_keys_used = False
        self.paused = False
        self.quit = False
        self.reset_requested = False
        self.push_requested = False
        self.push_side = 1.0  # pushes alternate left and right
        self.overlays = {"contacts": True, "assist": True, "target": True}
        self.show_keys = True

    def press(self, key):
        """Apply one key (VTK key name, e.g. "Up", "space", "1", "r"). Returns True if the key is ours."""
        if key == "Up":
            self.target_speed = min(MAX_SPEED, round(self.target_speed + SPEED_STEP, 3))
            self.speed_keys_used = True
        elif key == "Down":
            self.target_speed = max(0.0, round(self.target_speed - SPEED_STEP, 3))
            self.speed_keys_used = True
        elif key in ("Left", "Right"):
            step = TURN_STEP if key == "Left" else -TURN_STEP
            self.turn_rate = min(MAX_TURN, max(-MAX_TURN, round(self.turn_rate + step, 3)))
            self.speed_keys_used = True
        elif key.isdigit() and key != "0":
            index = int(key) - 1
            if index < len(self.skills):
                self.skill = self.skills[index]
                self.skill_requested = True
                if self.skill in SKILL_KEY_SPEED:
                    self.target_speed = SKILL_KEY_SPEED[self.skill]
        elif key == "space":
            self.paused = not self.paused
        elif key == "r":
            self.reset_requested = True
        elif key == "p":
            self.push_requested = True
        elif key in ("c", "a", "g"):
            kind = {"c": "contacts", "a": "assist", "g": "target"}[key]
            self.overlays[kind] = not self.overlays[kind]
        elif key == "h":
            self.show_keys = not self.show_keys
        elif key in ("q", "Escape"):
            self.quit = True
        else:
            return False
        return True

    def take_push(self):
        """A push force (3,) if one was requested since the last call, else None."""
        if not self.push_requested:
            return None
        self.push_requested = False
        self.push_side = -self.push_side
        return np.array([0.0, PUSH_NEWTONS * self.push_side, 0.0])


# ------------------------------------------------------------------------------------------------
# From an environment to frames
# ------------------------------------------------------------------------------------------------
def model_shape_arrays(model):
    """(shape_type, shape_size, shape_body, body_names) of a physics.Model (arrays on model or model.tree)."""
    source = model if hasattr(model, "shape_type") else model.tree
    return source.shape_type, source.shape_size, source.shape_body, getattr(model, "body_names", None)


def body_weight_newtons(model, gravity=9.81):
    """W = m g (N) of a model with ``total_mass()`` (kg), for the force arrows' scale; else the default."""
    from edubiped.render.scene import DEFAULT_BODY_WEIGHT_N

    total_mass = getattr(model, "total_mass", None)
    return float(total_mass()) * gravity if callable(total_mass) else DEFAULT_BODY_WEIGHT_N


def target_velocity_vector(value, heading=0.0):
    """The target velocity as a world vector: a speed (m/s) along the commanded ``heading`` (rad from
    +x, counter-clockwise), or an (x, y[, z]) vector."""
    value = np.atleast_1d(np.asarray(value, dtype=float))
    vector = np.zeros(3)
    if value.size == 1:
        vector[0], vector[1] = value[0] * np.cos(heading), value[0] * np.sin(heading)
    else:
        vector[:min(3, value.size)] = value[:3]
    return vector


def hud_from_info(info, skill=None, lesson=None):
    """The HUD dict for one step: skill, target and actual forward speed, the turn rate commanded
    (where the env turns), lesson, time."""
    hud = {}
    skill = info.get("skill", skill)
    if skill is not None:
        hud["skill"] = skill
    if "target_velocity" in info:
        hud["target_speed"] = float(np.linalg.norm(target_velocity_vector(info["target_velocity"])[:2]))
    if "pelvis_velocity" in info:
        hud["speed"] = float(np.linalg.norm(np.asarray(info["pelvis_velocity"])[:2]))
    if "turn_rate" in info:
        hud["turn_rate"] = float(info["turn_rate"])
    lesson = info.get("lesson", lesson)
    if lesson is not None:
        hud["lesson"] = lesson
    if "time" in info:
        hud["time"] = float(info["time"])
    return hud


class EnvRenderer:
    """Frames of a running env: ``EnvRenderer(env).draw(info) -> (H, W, 3) uint8``.

    Reads ``env.model`` once (shapes), then per call ``env.shape_poses()`` and these optional ``info``
    keys: pelvis_position (3,), pelvis_velocity, target_velocity, skill, lesson, time,
    contact_points / contact_forces (K, 3), assist_points / assist_forces (K, 3).
    ``live=True`` opens a window (needs a display) instead of rendering off screen.
    """

    def __init__(self, env, live=False, window_size=(640, 480)):
        self.env = env
        shape_type, shape_size, shape_body, body_names = model_shape_arrays(env.model)
        self.scene = SceneRenderer(shape_type, shape_size, shape_body, body_names=body_names,
                                   off_screen=not live, window_size=window_size,
                                   body_weight_n=body_weight_newtons(env.model))
        self.live = live

    def update(self, info=None, hud_extra=None):
        """Move the scene to the env's current state; info is the last step's (or reset's) info."""
        info = info or {}
        rotation, position = self.env.shape_poses()
        if "pelvis_position" in info:
            pelvis = np.asarray(info["pelvis_position"], dtype=float)
        else:
            pelvis = np.asarray(self.env.q[0:3], dtype=float)
        hud_extra = dict(hud_extra or {})
        # The player's chosen skill (live) wins over the env's, and stays first in the HUD.
        skill = hud_extra.pop("skill", None) or info.get("skill") or getattr(self.env, "skill", None)
        hud = hud_from_info({**info, "skill": skill} if skill else info)
        hud.update(hud_extra)
        overlays = self.scene.overlays_visible
        self.scene.update(
            rotation, position, pelvis, hud=hud,
            contact_points=info.get("contact_points") if overlays["contacts"] else None,
            contact_forces=info.get("contact_forces") if overlays["contacts"] else None,
            assist_points=info.get("assist_points") if overlays["assist"] else None,
            assist_forces=info.get("assist_forces") if overlays["assist"] else None,
            target_velocity=target_velocity_vector(info["target_velocity"], info.get("commanded_heading", 0.0))
            if overlays["target"] and "target_velocity" in info else None,
        )

    def draw(self, info=None, hud_extra=None):
        """update() then render: returns the frame (off screen) or shows it in the window (live)."""
        self.update(info, hud_extra)
        if self.live:
            self.scene.show_live()
            return None
        return self.scene.frame()

    def close(self):
        self.scene.close()


# ------------------------------------------------------------------------------------------------
# Commands to the env (duck-typed: an env without a method simply ignores that key)
# ------------------------------------------------------------------------------------------------
def apply_commands(env, controls):
    """Forward a requested skill, then the target speed and turn rate, to the env, if it supports
    them; then the controls' skill is the env's active one (an env whose speed axis picks the skill
    may switch)."""
    if controls.skill_requested or getattr(env, "skill", controls.skill) != controls.skill:
        controls.skill_requested = False
        if hasattr(env, "set_skill") and getattr(env, "skill", None) != controls.skill:
            env.set_skill(controls.skill)
    if hasattr(env, "set_target_speed"):
        env.set_target_speed(controls.target_speed)
    if hasattr(env, "set_turn_rate"):
        env.set_turn_rate(controls.turn_rate)
    controls.skill = getattr(env, "skill", controls.skill)


def apply_push(env, force):
    """Ask the env to push the pelvis with force (N) for PUSH_SECONDS; False if it cannot."""
    if force is None or not hasattr(env, "push"):
        return False
    env.push(force, duration=PUSH_SECONDS)
    return True


# ------------------------------------------------------------------------------------------------
# The play loop
# ------------------------------------------------------------------------------------------------
def play(make_env, policy, *, episodes=1, seconds=None, record=None, deterministic=True, skill="walk",
         speed=None, fps=None, window_size=(640, 480), policies_by_skill=None, on_episode_end=None,
         schedule=None, on_step=None):
    """Run a policy in an env, live (record=None) or headless into record (an .mp4 or .gif path).

    make_env(render_mode) -> env with reset/step, ``model``, ``q`` and ``shape_poses()``; we render
    ourselves, so it is called with render_mode=None. policy.act(obs, deterministic) -> action; with
    ``policies_by_skill`` {skill: policy}, the env's active skill's policy acts (``policy`` where it
    has none). seconds caps each episode's simulated time (default: until the env ends it).
    ``schedule`` (a :class:`CommandSchedule`) sets the target speed and turn rate from each
    episode's time (in the live viewer until an arrow key is pressed). ``on_step(time_s, env, info)`` is called after every
    step (for tests and logs). Returns a list of per-episode dicts (steps, seconds, return, and
    ``skills``: the (time, skill) of each change of active skill). In the live viewer, episodes repeat
    until `q`.
    """
    if record is not None:
        check_video_path(record)  # fail before any simulation
    env = make_env(None)
    control_dt = float(getattr(env, "control_dt", getattr(env, "dt", 1.0 / 30.0)))
    fps = fps or round(1.0 / control_dt)
    skills = tuple(getattr(env, "skills", DEFAULT_SKILLS))
    if speed is None:
        speed = 0.0 if skill == "stand" else float(getattr(env, "target_speed", 1.0))
    controls = PlayerControls(target_speed=speed, skill=skill, skills=skills)
    policies_by_skill = dict(policies_by_skill or {})

    summaries = []
    renderer = recorder = None
    try:
        renderer = EnvRenderer(env, live=record is None, window_size=window_size)
        if record is None:
            bind_player_keys(renderer.scene, controls)
        else:
            recorder = Recorder(record, fps=fps)
        episode = 0
        while (recorder is None and not controls.quit) or (recorder is not None and episode < episodes):
            summaries.append(_run_episode(env, policy, policies_by_skill, renderer, recorder, controls,
                                          seconds, control_dt, deterministic, seed=episode,
                                          schedule=schedule, on_step=on_step))
            if on_episode_end is not None:
                on_episode_end(episode, summaries[-1])
            episode += 1
        if recorder is not None:
            recorder.close()  # publish the video only after every episode was recorded
    finally:
        if recorder is not None:
            recorder.abort()  # no-op after close(); removes the partial file after an error or Ctrl-C
        if renderer is not None:
            renderer.close()
        if hasattr(env, "close"):
            env.close()
    return summaries


def _run_episode(env, policy, policies_by_skill, renderer, recorder, controls, seconds, control_dt,
                 deterministic, seed, schedule=None, on_step=None):
    obs, info = env.reset(seed=seed)
    if schedule is not None and not controls.speed_keys_used:
        controls.target_speed, controls.turn_rate = schedule.at(0.0)
    apply_commands(env, controls)
    skill_changes = [(0.0, controls.skill)]
    steps, total_return, sim_time = 0, 0.0, 0.0
    terminated = truncated = False
    live = recorder is None
    next_frame_time = time.perf_counter()
    while True:
        if live and controls.quit:
            break
        if controls.reset_requested:
            controls.reset_requested = False
            break
        if not (live and controls.paused):
            if schedule is not None and not controls.speed_keys_used:
                controls.target_speed, controls.turn_rate = schedule.at(sim_time)
            apply_commands(env, controls)
            if controls.skill != skill_changes[-1][1]:
                skill_changes.append((round(sim_time, 6), controls.skill))
            if hasattr(env, "observation"):  # the command just set, not the last step's
                obs = env.observation()
            pushed = apply_push(env, controls.take_push())
            active_policy = policies_by_skill.get(controls.skill, policy)
            action = active_policy.act(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, info = env.step(action)
            info = dict(info)
            info.setdefault("time", sim_time + control_dt)
            total_return += float(reward)
            steps += 1
            sim_time += control_dt
            if on_step is not None:
                on_step(sim_time, env, info)
            status = ("pushed  " if pushed else "") + ("paused" if controls.paused else "")
            if schedule is not None and not controls.speed_keys_used:
                status += schedule.next_change_text(sim_time)
            renderer.scene.set_status(status)
        else:
            renderer.scene.set_status("paused (space)")
        frame = renderer.draw(info, hud_extra={"skill": controls.skill})
        if recorder is not None:
            recorder.add(frame)
        else:
            if renderer.scene.window_closed():
                controls.quit = True
            # Real time: wait out the rest of this control step.
            next_frame_time += control_dt
            delay = next_frame_time - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                next_frame_time = time.perf_counter()
        if not (live and controls.paused) and (terminated or truncated or
                                               (seconds is not None and sim_time >= seconds - 1e-9)):
            break
    return {"steps": steps, "seconds": sim_time, "return": total_return, "skills": skill_changes}


def bind_player_keys(scene, controls):
    """Connect the keys of KEY_TABLE to controls in a live SceneRenderer, taking over clashing keys."""
    scene.show_key_table(key_table_text())
    iren = scene.plotter.iren

    def on_key(key):
        def handler():
            controls.press(key)
            for kind, visible in controls.overlays.items():
                scene.set_overlay_visible(kind, visible)
            scene.set_key_table_visible(controls.show_keys)
        return handler

    ours = ["Up", "Down", "Left", "Right", "space", "r", "p", "c", "a", "g", "h", "q", "Escape"] + [str(d) for d in range(1, 10)]
    for key in ours:
        iren.clear_events_for_key(key)  # drop pyvista's own binding (Up/Down zoom, q close-prep)
        scene.plotter.add_key_event(key, on_key(key))
    _take_over_keys(iren.interactor, set(ours))


def _take_over_keys(interactor, keys):
    """Stop VTK's interactor style from also acting on our keys (r resets the camera, p picks, q exits).

    VTK's style reacts to CharEvent; we replace its observer with one that passes every other key on.
    """
    style = interactor.GetInteractorStyle()
    interactor.RemoveObservers("CharEvent")

    def on_char(caller, _event):
        if caller.GetKeySym() not in keys and style is not None:
            style.OnChar()

    interactor.AddObserver("CharEvent", on_char)
