"""The biped with several skills, one agent, as ``edubiped play`` drives it: the paper's Player Brain.

``PlayerSkillEnv`` wraps a ``BipedVecEnv`` of one agent and several skills (``skills=("stand",
"walk")``) and gives it the interface :func:`edubiped.render.player.play` uses (that of
``edubiped.envs.BipedEnv``: reset, step, model, q, shape_poses, push, set_target_speed, set_turn_rate,
set_skill).
The player's speed v (m/s, the Up/Down keys or a scripted schedule) is the speed axis of a
``PlayerInput`` under a ``ControllerAgent`` (``edubiped.envs.controller``): |v| under the input's
stand threshold makes stand the active skill, with target 0; a larger v makes walk active, with the
target v clipped into walk's speed range. A switch changes the active skill without a reset
(``BipedVecEnv.set_skill``), and ``skill`` is the active one, so the HUD shows it. The policy that
acts is the active skill's (``play``'s ``policies_by_skill``): the same choice as
``edubiped.pretrained.SwitchingController``, since stand's target is 0 and walk's at least 0.6 m/s.
"""
import numpy as np

import physics
from edubiped.envs.controller import ControllerAgent, PlayerInput


class PlayerSkillEnv:
    """One agent of ``vec_env`` (a ``BipedVecEnv`` with ``num_envs == 1`` and several skills), its skill
    and target speed set from the player's speed axis (module docstring). ``switch_at`` and
    ``switch_timeout``: a timed switch, as the run was trained (``ControllerAgent``)."""

    def __init__(self, vec_env, switch_at="none", switch_timeout=1.0, stand_threshold=None):
        if vec_env.num_envs != 1:
            raise ValueError(f"PlayerSkillEnv drives one agent, the env has {vec_env.num_envs}")
        self._vec = vec_env
        self._vec.autoreset = False  # play resets itself when an episode ends
        extra = {} if stand_threshold is None else {"stand_threshold": stand_threshold}
        # a skill trained on a range of commanded speeds is driven within it
        ranges = {name: tuple(config["target_velocity"]) for name, config in vec_env.skill_configs.items()
                  if isinstance(config["target_velocity"], (list, tuple))}
        self.player_input = PlayerInput(vec_env.skills, ranges=ranges, **extra)
        self.controller = ControllerAgent(vec_env, self.player_input, "global", switch_at, switch_timeout)
        self.skills = tuple(vec_env.skills)
        self.model = vec_env.model
        self.control_dt = vec_env.control_dt
        self.observation_space = vec_env.single_observation_space
        self.action_space = vec_env.single_action_space
        self.target_speed = self.player_input.choose(1.0)[1]  # what play starts at: walking, 1 m/s

    skill = property(lambda self: str(self._vec.active_skills()[0]), doc="the active skill")
    config = property(lambda self: self._vec.config, doc="the resolved env configuration (read-only)")
    q = property(lambda self: self._vec.scene.q[0])

    def reset(self, seed=None, options=None):
        obs, info = self._vec.reset(seed=seed)
        self.controller.start()
        return obs[0], self._single(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self._vec.step(np.asarray(action, np.float64)[None])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._single(info)

    def observation(self):
        """The observation now, with the target speed as the last command set it."""
        return self._vec.observation()[0]

    def set_target_speed(self, speed):
        """The player's speed axis (m/s): picks the active skill and its target (module docstring)."""
        self.player_input.speed = float(speed)
        self.controller.decide()

    def set_turn_rate(self, rate):
        """The player's turn axis (rad/s, left positive), where the env turns (``env.turn_rate`` set:
        its policies observe the turn rate); elsewhere ignored, so that a walk that never learned to
        turn is not asked to."""
        if self._vec.turning:
            self._vec.set_turn_rate(0.0 if self.skill == "stand" else float(rate))

    def set_skill(self, name):
        """A skill key: make ``name`` active now, at its own target speed."""
        self._vec.set_skill([0], name)

    def push(self, force, duration=0.2):
        if np.isscalar(force):
            force = (0.0, float(force), 0.0)
        self._vec.push(0, force, duration)

    def shape_poses(self):
        return physics.shape_poses(self.model, self.q)

    def _single(self, info):
        """The vector env's info for agent 0, with the keys the renderer draws."""
        single = {key: info[key][0] for key in ("pelvis_position", "pelvis_velocity") if key in info}
        single.update(target_velocity=float(info["target_velocity"][0]), time=float(info["time"][0]),
                      fell=bool(info["fell"][0]), skill=self.skill,
                      commanded_heading=float(info["commanded_heading"][0]))
        if self._vec.turning:
            single["turn_rate"] = float(info["turn_rate"][0])
        scene = self._vec.scene
        active = scene.contact_active[0] & (scene.contact_force[0, :, 2] > 0.0)
        single["contact_points"] = scene.contact_point[0, active].copy()
        single["contact_forces"] = scene.contact_force[0, active].copy()
        assistant = self._vec.assistant
        if assistant is not None and "assist_scale" in info:  # the Balance Assistant's force, at the pelvis
            single["assist_points"] = info["pelvis_position"][:1].copy()
            single["assist_forces"] = assistant.applied[:1, 3:].copy()
        return single

    def close(self):
        pass
