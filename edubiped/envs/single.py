"""One biped agent as a ``gymnasium.Env``: ``EduBiped-Walk-v0`` and ``EduBiped-Stand-v0``."""
import gymnasium
import numpy as np

import physics
from edubiped.envs.config import SKILLS, resolve_config
from edubiped.envs.vector import BipedVecEnv
from edubiped.envs.warmup import start_if_cold

class BipedEnv(gymnasium.Env):
    """One biped agent as a ``gymnasium.Env`` (see ``BipedVecEnv`` for the dynamics).

    ``info`` every step: ``pelvis_position`` (world, m), ``pelvis_velocity`` (world, m/s),
    ``target_velocity`` (m/s), ``fell``, ``unstable`` (the physics blew up and the agent was reset),
    ``reward_terms`` {term: weighted value}, ``time`` (s); with a ``curriculum`` (the Balance
    Assistant, for watching it) also ``assist_scale``, ``assist_points`` and ``assist_forces``.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 33}

    def __init__(self, skill="walk", config=None, render_mode=None, curriculum=None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        start_if_cold()  # a first run: Python at once while the kernels compile elsewhere (envs/warmup.py)
        self._vec = BipedVecEnv(1, skill=skill, config=config, autoreset=False, curriculum=curriculum)
        self.skills = SKILLS
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space
        self.model = self._vec.model
        self.control_dt = self._vec.control_dt
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.control_dt)))
        self._renderer = None
        self._last_info = {}

    skill = property(lambda self: self._vec.skill)
    config = property(lambda self: self._vec.config)
    q = property(lambda self: self._vec.scene.q[0])

    def _single(self, info):
        single = {key: (value[0] if isinstance(value, np.ndarray) else value) for key, value in info.items()
                  if key in ("pelvis_position", "pelvis_velocity", "target_velocity", "fell", "unstable", "time",
                             "turn_rate", "commanded_heading")}
        if not self._vec.turning:
            single.pop("turn_rate", None)
        single["fell"] = bool(single["fell"])
        single["unstable"] = bool(single["unstable"])
        single["target_velocity"] = float(single["target_velocity"])
        single["time"] = float(single["time"])
        single["reward_terms"] = {name: float(value[0]) for name, value in info.get("reward_terms", {}).items()}
        single["skill"] = self.skill
        scene = self._vec.scene
        active = scene.contact_active[0] & (scene.contact_force[0, :, 2] > 0.0)
        single["contact_points"] = scene.contact_point[0, active].copy()
        single["contact_forces"] = scene.contact_force[0, active].copy()
        if self._vec.assistant is not None:  # the Balance Assistant's force, drawn at the pelvis
            single["assist_scale"] = float(info["assist_scale"][0]) if "assist_scale" in info else 1.0
            single["assist_points"] = info["pelvis_position"][:1].copy()
            single["assist_forces"] = self._vec.assistant.applied[:1, 3:].copy()
        return single

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        if seed is None and not getattr(self, "_seeded", False):
            seed = int(self.np_random.integers(2**31))  # gymnasium's own seeding when none is given
        self._seeded = True
        obs, info = self._vec.reset(seed=seed)
        self._last_info = self._single(info)
        if self.render_mode == "human":
            self.render()
        return obs[0], self._last_info

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        obs, reward, terminated, truncated, info = self._vec.step(action[None])
        self._last_info = self._single(info)
        if self.render_mode == "human":
            self.render()
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._last_info

    def shape_poses(self):
        """World rotations (S, 3, 3) and centres (S, 3) of the collision shapes, for drawing."""
        return physics.shape_poses(self.model, self.q)

    def push(self, force, duration=0.2):
        """Push the pelvis with a world-frame force (N) for ``duration`` seconds."""
        if np.isscalar(force):
            force = (0.0, float(force), 0.0)
        self._vec.push(0, force, duration)

    def set_target_speed(self, speed):
        self._vec.set_target_velocity(speed)

    def set_turn_rate(self, rate):
        """The commanded turn rate (rad/s, left positive) from now on, where the env turns
        (``env.turn_rate`` set); elsewhere ignored (its policy never observed one)."""
        if self._vec.turning:
            self._vec.set_turn_rate(rate)

    def set_skill(self, name):
        """Switch to another skill's reward, termination and target speed, keeping the state."""
        config = resolve_config(name, {k: v for k, v in self.config.items()
                                       if k not in ("skill", "reward", "target_velocity",
                                                    "termination_height", "termination_angle")})
        self._vec.config = config
        self._vec.skill = name
        target = config["target_velocity"]
        self._vec.set_target_velocity(target if not isinstance(target, (list, tuple)) else sum(target) / 2)

    def render(self):
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from edubiped.render import (
                EnvRenderer,  # lazy: pyvista is an optional extra
            )
            self._renderer = EnvRenderer(self, live=self.render_mode == "human")
        return self._renderer.draw(self._last_info)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

