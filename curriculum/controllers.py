"""Who advances the lessons: one ``AgentCurriculumController`` per agent, one
``GlobalCurriculumController`` per skill (the paper's Academy-level controller, §5.4).

The agent controller sees each of its episodes end (time alive t, distance d, return R, target
speed v̂) and applies the milestone rule of ``lessons.py``: a milestone when the episode's progress
τ >= T (at most k in a lesson, each taking 1/k of the way to the next lesson's scale), and *ready*
once it has k milestones and an episode with τ >= z T and R >= L eR.

The global controller decides when lessons change, by its rule:

* ``independent``: each agent advances on its own as soon as it is ready (no global step);
* ``first``: the first agent ready advances every agent (the fastest learner sets the pace);
* ``majority``: every agent advances once more than half of them are ready (the default: one lucky
  episode does not take the help away from all, and a few laggards do not hold everyone back);
* ``mean``: every agent advances once the mean over agents of their last episode's τ and R meets
  the criteria and the agents have k milestones on average.

With ``unassisted_share`` > 0 an agent's episode is helped or not as ``unassisted_episode`` draws
it; an unhelped one changes nothing here (its scale is 0 while it runs).

On a global advance every agent moves to the new lesson with its milestone count reset to 0, and
eR becomes the return of the episode that triggered it (``first``, ``independent``) or the mean
return of the agents' last episodes (``majority``, ``mean``). So within a lesson the agents'
assistance differs only by the milestones each has reached, and the lesson is the same for all
(except under ``independent``).
"""
import numpy as np


def unassisted_episode(share, agent, episode, seed=0, help_seconds=0.0):
    """Whether episode number ``episode`` (0, 1, ...) of ``agent`` runs without help, with
    probability ``share``, and when its help ends (s; drawn uniformly in [0, help_seconds]): draws
    from a generator keyed by (seed, agent, episode), so the same episode gets the same answer after
    a resume, with no generator state to save. Returns (unassisted, help_until); a helped episode
    has help_until = inf."""
    if share <= 0.0:
        return False, np.inf
    draw = np.random.default_rng((seed, agent, episode)).random(2)
    if draw[0] >= share:
        return False, np.inf
    return True, float(draw[1] * help_seconds)


def window_draw(agent, episode, window):
    """A uniform number in [0, 1) for each (agent, episode, window) (integer arrays of one shape): a
    hash (splitmix64's finaliser), so that a resumed run draws the same, with no generator state to
    save, and a decision needs no Python call per agent."""
    with np.errstate(over="ignore"):
        x = (np.asarray(agent, np.uint64) * np.uint64(0x9E3779B97F4A7C15)
             ^ np.asarray(episode, np.uint64) * np.uint64(0xBF58476D1CE4E5B9)
             ^ np.asarray(window, np.uint64) * np.uint64(0x94D049BB133111EB) ^ np.uint64(0x2545F4914F6CDD1D))
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        x = x ^ (x >> np.uint64(31))
    return (x >> np.uint64(11)).astype(np.float64) / float(2 ** 53)


class AgentCurriculumController:
    """The milestone rule for one agent (a plain object: a few numbers, updated once per episode)."""

    def __init__(self, curriculum):
        self.curriculum = curriculum
        self.lesson = 0
        self.milestones = 0
        self.expert_reward = -np.inf  # eR: no reward condition before the first advance
        self.ready = False
        self.last = (0.0, 0.0)  # (τ, R) of the last episode
        self.recent = []  # (τ, R) of the last n episodes (``episodes_averaged``), oldest first

    @property
    def scale(self):
        """The assistance scale of the lesson and milestones reached (an unhelped episode has it only
        until its help ends: ``GlobalCurriculumController.scales``)."""
        return self.curriculum.scale(self.lesson, self.milestones)

    def episode_ended(self, time_alive, distance, episode_return, target_speed):
        """Count a milestone, update ``ready``; returns True when this episode made the agent ready."""
        c = self.curriculum
        tau = c.progress(time_alive, distance, target_speed)
        self.last = (tau, float(episode_return))
        self.recent = (self.recent + [self.last])[-c.n:]
        if self.lesson >= c.last_lesson:
            return False
        if tau >= c.T and self.milestones < c.k:
            self.milestones += 1
        was_ready = self.ready
        if len(self.recent) == c.n and self.milestones >= c.k:
            mean_tau, mean_return = np.mean(self.recent, axis=0)
            if mean_tau >= c.z * c.T and mean_return >= c.L * self.expert_reward:
                self.ready = True
        return self.ready and not was_ready

    def advance(self, expert_reward):
        self.lesson += 1
        self.milestones = 0
        self.ready = False
        self.expert_reward = float(expert_reward)

    def state_dict(self):
        return {"lesson": self.lesson, "milestones": self.milestones, "expert_reward": self.expert_reward,
                "ready": self.ready, "last": list(self.last), "recent": [list(x) for x in self.recent]}

    def load_state_dict(self, state):
        self.lesson, self.milestones = int(state["lesson"]), int(state["milestones"])
        self.expert_reward, self.ready = float(state["expert_reward"]), bool(state["ready"])
        self.last = tuple(state["last"])
        self.recent = [tuple(x) for x in state.get("recent", [self.last])]


class GlobalCurriculumController:
    """The agents of one skill, kept in step by ``curriculum.rule`` (module docstring).

    ``episode_ended(agent, ...)`` returns the lesson changes it caused, each a dict
    {agent (or -1 for all), lesson, scale, time, distance, progress, return (of the episode that
    triggered it), expert_reward (the new eR), rule}: what a ``CurriculumMonitor`` records.
    """

    def __init__(self, curriculum, n_agents, skill="walk"):
        self.curriculum = curriculum
        self.skill = skill
        self.agents = [AgentCurriculumController(curriculum) for _ in range(n_agents)]
        # Which episodes are helped (``unassisted_share``): per agent, episodes ended so far and when
        # the help of the episode under way ends (s; inf: helped throughout). Kept here, not in the
        # agent controller, so the milestone rule stays the paper's (and exercise 7.1's).
        self._episodes = np.zeros(n_agents, np.int64)
        self._help_until = np.full(n_agents, np.inf)
        for k in range(n_agents):
            self._draw_episode(k)
        self._update_scales()

    def scales(self, time=None):
        """The assistance scale in force for each agent, (N,), at ``time`` (s, (N,): each agent's time
        in its episode; None: its start). Kept up to date at each episode's end (the only time the
        lessons change), so that a decision reads it without a Python call per agent; an unhelped
        episode has its lesson's scale until its ``help_until``, then 0."""
        if time is None:
            return np.where(self._help_until > 0.0, self._scales, 0.0)
        time = np.asarray(time, dtype=float)
        scales = self._scales
        window_seconds = self.curriculum.table["help_windows"]
        if window_seconds > 0.0:  # intermittent help: whole, in a share s of the windows
            window = np.floor(time / window_seconds).astype(np.int64)
            on = window_draw(np.arange(len(self.agents)), self._episodes, window) < scales
            scales = np.where(on, 1.0, 0.0)
        return np.where(time < self._help_until, scales, 0.0)

    def _update_scales(self):
        self._scales = np.array([agent.scale for agent in self.agents])

    def _draw_episode(self, k):
        """Whether agent k's next episode (number ``_episodes[k]``) is helped, and until when."""
        c = self.curriculum
        self._help_until[k] = unassisted_episode(c.unassisted_share, k, int(self._episodes[k]),
                                                 help_seconds=c.unassisted_help_seconds)[1]

    def helped(self, k):
        """Whether agent k's episode under way is helped throughout."""
        return self._help_until[k] == np.inf

    def lessons(self):
        return np.array([agent.lesson for agent in self.agents])

    def episode_ended(self, k, time_alive, distance, episode_return, target_speed):
        changes = self._episode_ended(k, time_alive, distance, episode_return, target_speed)
        self._update_scales()
        return changes

    def _episode_ended(self, k, time_alive, distance, episode_return, target_speed):
        c, agent = self.curriculum, self.agents[k]
        helped = self.helped(k)
        self._episodes[k] += 1
        self._draw_episode(k)
        if not helped:  # practice without help: no milestone, no lesson change
            return []
        became_ready = agent.episode_ended(time_alive, distance, episode_return, target_speed)
        tau, R = agent.last
        event = {"time": float(time_alive), "distance": float(distance), "progress": float(tau), "return": R,
                 "rule": c.rule}
        if c.rule == "independent":
            if agent.ready:
                agent.advance(R)
                return [dict(event, agent=k, lesson=agent.lesson, scale=c.scale(agent.lesson, agent.milestones),
                             expert_reward=R)]
            return []
        if agent.lesson >= c.last_lesson:
            return []
        if c.rule == "first":
            go, expert = became_ready, R
        elif c.rule == "majority":
            go = sum(a.ready for a in self.agents) > len(self.agents) / 2
            expert = float(np.mean([a.last[1] for a in self.agents]))
        else:  # mean
            taus = [a.last[0] for a in self.agents]
            returns = [a.last[1] for a in self.agents]
            expert = float(np.mean(returns))
            go = (np.mean([a.milestones for a in self.agents]) >= c.k and np.mean(taus) >= c.z * c.T
                  and expert >= c.L * agent.expert_reward)
            event.update(progress=float(np.mean(taus)), **{"return": expert})
        if not go:
            return []
        for each in self.agents:
            each.advance(expert)
        return [dict(event, agent=-1, lesson=agent.lesson, scale=c.scale(agent.lesson, agent.milestones), expert_reward=expert)]

    def state_dict(self):
        return {"skill": self.skill, "agents": [agent.state_dict() for agent in self.agents],
                "episodes": self._episodes.tolist(), "help_until": self._help_until.tolist()}

    def load_state_dict(self, state):
        for agent, agent_state in zip(self.agents, state["agents"]):
            agent.load_state_dict(agent_state)
        if "episodes" in state:  # checkpoints from before unassisted episodes: every episode helped
            self._episodes[:] = state["episodes"]
            self._help_until[:] = state["help_until"]
        self._update_scales()
