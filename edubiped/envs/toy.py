"""A tiny vector environment with the same contract as `edubiped.envs.BipedVecEnv`.

Each agent is a point mass in ``dim`` dimensions (default 2) that must reach a random target and stay
there. It steps in microseconds, so PPO can be tested (and taught) in seconds instead of hours, and it
exercises every part of the contract the trainer relies on: SAME_STEP autoreset with
``info["final_obs"]``, termination (leaving the arena) versus truncation (time limit), per-term rewards,
``info["episode"]`` statistics and ``get_state()/set_state()`` for exact resume.

Dynamics (semi-implicit Euler, time step ``dt``)::

    v ← damping · v + force_scale · a · dt        a ∈ [−1, 1]^dim
    p ← p + v · dt

Observation: ``[target − p, v]`` (2·dim floats). Reward terms per step:

- ``reach  = exp(−2 ‖target − p‖)``: 1 at the target, so staying near it pays every step;
- ``effort = −0.01 ‖a‖²``: a small cost on force.

The episode terminates when ``‖p‖ > arena_radius`` (the agent "fell off") and is truncated after
``max_episode_steps``. Rewards are positive on purpose: with negative rewards, leaving the arena early
would be the best policy.
"""
import gymnasium
import numpy as np

VALID_CONFIG_KEYS = {
    "dim": "int ≥ 1, number of dimensions (= action size)",
    "max_episode_steps": "int ≥ 1, time limit (truncation)",
    "dt": "float > 0, time step in seconds",
    "arena_radius": "float > 0, leaving it terminates the episode",
    "target_velocity": "ignored (accepted so biped configs also run on the toy env)",
    "gait_period": "ignored (as target_velocity)",
}


class PointMassVecEnv:
    """``num_agents`` point masses stepped together in numpy; see the module docstring."""

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}

    def __init__(self, num_agents=8, skill="reach", config=None, seed=None):
        config = dict(config or {})
        unknown = sorted(set(config) - set(VALID_CONFIG_KEYS))
        if unknown:
            valid = ", ".join(f"{k} ({v})" for k, v in VALID_CONFIG_KEYS.items())
            raise ValueError(f"unknown toy env key(s) {unknown}; valid keys: {valid}")
        self.num_envs = int(num_agents)
        self.skill = skill
        self.dim = int(config.get("dim", 2))
        self.max_episode_steps = int(config.get("max_episode_steps", 100))
        self.dt = float(config.get("dt", 0.05))
        self.arena_radius = float(config.get("arena_radius", 3.0))
        self.damping = 0.9
        self.force_scale = 20.0
        obs_dim = 2 * self.dim
        self.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (self.dim,), np.float32)
        self.observation_space = gymnasium.spaces.Box(
            -np.inf, np.inf, (self.num_envs, obs_dim), np.float32
        )
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (self.num_envs, self.dim), np.float32)
        self.rng = np.random.default_rng(seed)
        n = self.num_envs
        self.position = np.zeros((n, self.dim))
        self.velocity = np.zeros((n, self.dim))
        self.target = np.zeros((n, self.dim))
        self.episode_step = np.zeros(n, dtype=np.int64)
        self.episode_return = np.zeros(n)

    # -- helpers ---------------------------------------------------------------------------------
    def _respawn(self, mask):
        count = int(mask.sum())
        self.position[mask] = self.rng.uniform(-1.0, 1.0, (count, self.dim))
        self.velocity[mask] = 0.0
        self.target[mask] = self.rng.uniform(-1.0, 1.0, (count, self.dim))
        self.episode_step[mask] = 0
        self.episode_return[mask] = 0.0

    def _observe(self):
        return np.concatenate([self.target - self.position, self.velocity], axis=1).astype(np.float32)

    # -- contract --------------------------------------------------------------------------------
    def reset(self, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._respawn(np.ones(self.num_envs, dtype=bool))
        return self._observe(), {}

    def step(self, actions):
        actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        self.velocity = self.damping * self.velocity + self.force_scale * actions * self.dt
        self.position = self.position + self.velocity * self.dt
        distance = np.linalg.norm(self.target - self.position, axis=1)
        reward_terms = {
            "reach": np.exp(-2.0 * distance).astype(np.float32),
            "effort": (-0.01 * (actions**2).sum(axis=1)).astype(np.float32),
        }
        reward = reward_terms["reach"] + reward_terms["effort"]
        self.episode_step += 1
        self.episode_return += reward
        terminated = np.linalg.norm(self.position, axis=1) > self.arena_radius
        truncated = (self.episode_step >= self.max_episode_steps) & ~terminated
        done = terminated | truncated
        info = {
            "reward_terms": reward_terms,
            "fell": terminated.copy(),
            "unstable": np.zeros(self.num_envs, dtype=bool),
        }
        if done.any():
            info["final_obs"] = self._observe()
            info["_final_obs"] = done.copy()
            info["episode"] = {
                "r": self.episode_return.astype(np.float32).copy(),
                "l": self.episode_step.copy(),
            }
            info["_episode"] = done.copy()
            self._respawn(done)
        return self._observe(), reward.astype(np.float32), terminated, truncated, info

    def get_state(self):
        """Everything needed to continue bit-for-bit: positions, velocities, counters and the RNG."""
        return {
            "position": self.position.copy(),
            "velocity": self.velocity.copy(),
            "target": self.target.copy(),
            "episode_step": self.episode_step.copy(),
            "episode_return": self.episode_return.copy(),
            "rng": self.rng.bit_generator.state,
        }

    def set_state(self, state):
        self.position = np.array(state["position"], dtype=np.float64)
        self.velocity = np.array(state["velocity"], dtype=np.float64)
        self.target = np.array(state["target"], dtype=np.float64)
        self.episode_step = np.array(state["episode_step"], dtype=np.int64)
        self.episode_return = np.array(state["episode_return"], dtype=np.float64)
        self.rng.bit_generator.state = state["rng"]

    def close(self):
        pass
