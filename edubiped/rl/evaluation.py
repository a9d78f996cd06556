"""Evaluating policies: episodes run once, recorded per episode, then reduced.

``run_episodes(env, policy, ...)`` steps a vector env with a policy (unassisted: an env built
without a curriculum; a deterministic policy gives the same episodes for the same seed on the same
machine) and returns a record per episode, each an array over the episodes in the order they ended::

    agent         the agent that ran it
    fell          it ended in a fall
    cut           it was still under way when the evaluation stopped (``decisions``)
    time_alive    s, until the fall, the time limit or the cut
    length        decisions
    return        the sum of its rewards
    distance      m, the pelvis's displacement along +x (the target's direction); NaN without a pelvis
    forward_speed m/s, distance over time_alive: the one forward speed of every evaluation
    drift         m, |displacement across the target| (along y) at the end
    mean_abs_velocity  m/s, the mean over its decisions of the pelvis's horizontal speed
    switches      skill switches in it
    target_velocity  m/s, the target speed at its end

and ``totals``: the reward terms summed over every decision of every agent, and the decisions. With
``gait=True``, also the gait figures of all episodes (``edubiped.biped.gait``).

Which episodes: by default one per agent (an agent whose episode ends waits for the others); with
``episodes`` = K the agents go on (the env resets them) until K episodes have ended, the first K
kept; with ``decisions`` = T every agent acts for T decisions, going on after a fall, and the
episodes under way at the end are kept as cut. Pushes (``push``: force N, duration s, every s, in a
random horizontal direction), switches between stand and walk after random waits
(``switch_every``: (low, high) s), scripted ``commands`` (a function of the time, s, to the commanded
speed, m/s, and turn rate, rad/s, for every agent: a speed under ``STAND_BELOW`` makes stand the
active skill where the env has it, a larger one walk) and a ``controller`` that switches after each
step (a ``ControllerAgent``: its ``decide(done)``) are options; ``on_step`` and ``on_switch`` see
every step.

The acceptance of the shipped policies (``edubiped.pretrained``), a run's evaluation
(``training.evaluate_run``), the evaluation under switching of a multi-skill run
(``multiskill.evaluate_switching``) and the experiments' (``edubiped.experiments``) are reductions
over these records.
"""
import numpy as np

from edubiped.biped.gait import GaitRecorder
from edubiped.envs import BipedVecEnv
from edubiped.envs.config import resolve_config

#: m/s: a commanded speed under this is a stand (``run_episodes``'s ``commands``, as
#: ``edubiped.pretrained.SwitchingController`` reads the observed target speed).
STAND_BELOW = 0.05
#: Per-episode records of ``run_episodes``, in order.
RECORDS = ("agent", "fell", "cut", "time_alive", "length", "return", "distance", "forward_speed", "drift",
           "mean_abs_velocity", "switches", "target_velocity")


def unassisted_env(skill, episodes, seconds, config=None, skills=None):
    """A ``BipedVecEnv`` of ``episodes`` agents for episodes of at most ``seconds`` s, without the
    Balance Assistant: ``config`` the env keys beyond the skill's defaults (``episode_steps`` is set
    from ``seconds``), ``skills`` the skills an agent may switch between (default: ``skill`` alone)."""
    table = dict(config or {})
    defaults = resolve_config(skill, table)
    table["episode_steps"] = max(1, round(seconds / (defaults["physics_dt"] * defaults["decision_period"])))
    return BipedVecEnv(episodes, skill=skill, skills=skills or (skill,), config=table)


class _Episodes:
    """The episodes under way, one per agent, and those that ended (``run_episodes``)."""

    def __init__(self, n, start):
        self.start = start  # (N, 2) pelvis x, y at each episode's start, or None without a pelvis
        self.speed_sum, self.switches = np.zeros(n), np.zeros(n, np.int64)
        self.ended = []

    def end(self, agents, info, fell, cut, dt):
        if len(agents) == 0:
            return
        n = len(self.speed_sum)
        episode = info.get("episode") or {"r": np.full(n, np.nan), "l": np.zeros(n)}
        length = np.asarray(episode["l"], float)
        time = np.asarray(info["time"], float) if "time" in info else length * dt
        targets = np.asarray(info["target_velocity"], float) if "target_velocity" in info else np.full(n, np.nan)
        for k in agents:
            time_alive = float(time[k])
            if self.start is not None:
                end = np.asarray(info["pelvis_position"])[k, :2]
                distance, drift = end[0] - self.start[k, 0], abs(end[1] - self.start[k, 1])
            else:
                distance = drift = float("nan")
            self.ended.append((k, bool(fell[k]), cut, time_alive, float(length[k]), float(episode["r"][k]),
                               distance, distance / max(time_alive, 1e-9), drift,
                               self.speed_sum[k] / max(round(time_alive / dt), 1), int(self.switches[k]),
                               float(targets[k])))
        self.speed_sum[agents], self.switches[agents] = 0.0, 0

    def records(self, keep=None, by_agent=False):
        rows = self.ended[:keep] if keep is not None else self.ended
        if by_agent:  # one episode per agent: in the agents' order
            rows = sorted(rows, key=lambda row: row[0])
        columns = list(zip(*rows)) if rows else [()] * len(RECORDS)
        types = {"agent": np.int64, "fell": bool, "cut": bool, "switches": np.int64}
        return {name: np.asarray(column, dtype=types.get(name, float)) for name, column in zip(RECORDS, columns)}


def _command(env, speed, turn, agents):
    """The commanded speed (m/s) and turn rate (rad/s) for ``agents`` (a mask) now: in an env with
    stand and walk, stand where the speed is under STAND_BELOW (turning 0), else walk; a switch of
    skill only where it changes (``BipedVecEnv.set_skill``, which restarts the gait clock). Returns
    the (N,) mask of the agents switched."""
    skills = getattr(env, "skills", ())
    change = np.zeros(len(agents), bool)
    if "stand" in skills and "walk" in skills:
        wanted = "stand" if abs(speed) < STAND_BELOW else "walk"
        change = agents & (env.active_skills() != wanted)
        if change.any():
            env.set_skill(np.flatnonzero(change), wanted, target_velocity=speed)
        turn = 0.0 if wanted == "stand" else turn
    env.set_target_velocity(speed, agents)
    if getattr(env, "turning", False):
        env.set_turn_rate(turn, agents)
    return change


def run_episodes(env, policy, seed=0, gait=False, push=None, switch_every=None, walk_speed=1.0, rng_seed=None,
                 episodes=None, decisions=None, controller=None, after_reset=None, on_step=None, on_switch=None,
                 commands=None):
    """Episodes of ``policy`` in ``env`` (module docstring); agent i seeded with ``seed`` + i, as
    ``BipedVecEnv.reset`` does. ``policy``: raw observations (N, obs_dim) -> actions (N, act_dim).
    ``switch_every`` (low, high) s: stand and walk switch after waits drawn from it, the target 0 or
    ``walk_speed`` with them. ``rng_seed``: the draws of push directions and waits (default 10,000 +
    ``seed``). ``after_reset(env)``: called once after the reset (e.g. to give agents their first
    skills). ``on_step(info, done)``: after every step, before the controller decides;
    ``on_switch(switched)``: after it decides, its (N,) mask of agents switched. Returns (records, totals, gait figures or None): records {name: array over episodes},
    totals {"decisions": agent-decisions, "reward_terms": {term: sum}}."""
    n = env.num_envs
    dt = getattr(env, "control_dt", getattr(env, "dt", 1.0))
    obs, info = env.reset(seed=seed)
    if after_reset is not None:
        after_reset(env)
        obs = env.observation()
    has_pelvis = "pelvis_position" in info
    state = _Episodes(n, np.asarray(info["pelvis_position"])[:, :2].copy() if has_pelvis else None)
    recorder = GaitRecorder(env) if gait else None
    rng = np.random.default_rng(10_000 + seed if rng_seed is None else rng_seed)
    next_switch = rng.uniform(*switch_every, n) if switch_every is not None else None
    one_each = episodes is None and decisions is None
    running = np.ones(n, bool)
    totals = {"decisions": 0, "reward_terms": {}}
    step = 0
    while running.any() and (decisions is None or step < decisions):
        now = step * dt
        if push is not None and step > 0 and step % round(push["every"] / dt) == 0:
            for k in np.flatnonzero(running):
                angle = rng.uniform(0.0, 2.0 * np.pi)
                env.push(k, (push["force"] * np.cos(angle), push["force"] * np.sin(angle), 0.0), push["duration"])
        if next_switch is not None:
            for k in np.flatnonzero(running & (now >= next_switch)):
                other = "stand" if env.active_skills()[k] == "walk" else "walk"
                env.set_skill([k], other, target_velocity=walk_speed if other == "walk" else 0.0)
                next_switch[k] += rng.uniform(*switch_every)
                state.switches[k] += 1
            obs = env.observation()
        if commands is not None:
            state.switches += _command(env, *commands(now), running)
            obs = env.observation()
        obs, _, terminated, truncated, info = env.step(policy(obs))
        totals["decisions"] += int(running.sum())
        for name, value in info.get("reward_terms", {}).items():
            totals["reward_terms"][name] = totals["reward_terms"].get(name, 0.0) + float(np.sum(value[running]))
        if has_pelvis:
            state.speed_sum[running] += np.hypot(*info["pelvis_velocity"][running, :2].T)
        done = running & (np.asarray(terminated) | np.asarray(truncated))  # info is the ending step's
        if recorder is not None:
            recorder.record(env, info, done)
        if on_step is not None:
            on_step(info, done)
        state.end(np.flatnonzero(done), info, info.get("fell", np.zeros(n, bool)), False, dt)
        if controller is not None:
            switched = controller.decide(done)  # may hand agents to another skill, no reset
            state.switches += switched
            if on_switch is not None:
                on_switch(switched)
            obs = env.observation()
        if one_each:
            running &= ~done
        elif has_pelvis and done.any():  # the env has reset them: their next episode starts here
            state.start[done] = env.pelvis_positions()[done, :2]
        if episodes is not None and len(state.ended) >= episodes:
            break
        step += 1
    if decisions is not None and step >= decisions:  # the episodes under way, cut
        state.end(np.flatnonzero(running), info, np.zeros(n, bool), True, dt)
    return state.records(episodes, by_agent=one_each), totals, (recorder.figures() if recorder is not None else None)
