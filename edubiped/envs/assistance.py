"""The Balance Assistant curricula of a ``BipedVecEnv``'s skills, and all the env asks of them.

Each skill with an enabled ``curriculum.Curriculum`` has a ``GlobalCurriculumController`` (its
lessons and milestones) and a ``BalanceAssistant`` (the pelvis servo, which the physics applies in
every sub-step). An agent is helped at the scale of its active skill's curriculum. Each decision the
env calls, in order:

    apply(time, target, agent_skill, since_switch)   the servo's settings before the physics
    charge(reward, episode_return, agent_skill)      the help's cost taken from the reward, if any
    add_decision(...)                                 each agent's share of its active skill (several skills)
    episodes_ended(agents, ...)                       how each ended episode went, to the curricula

and a trainer reads ``pop_changes()`` (the lesson changes, for ``curriculum.CurriculumMonitor``).
With one skill the curriculum hears of whole episodes; with several, each skill's curriculum hears
of its own share of each episode (the time, distance and return while it was active, and its mean
target speed), so that a walk's lessons are not judged on the seconds an agent stood.
"""
import numpy as np

from curriculum import BalanceAssistant, GlobalCurriculumController

#: What a BalanceAssistant sets in the scene (its body servo's settings).
SERVO_FIELDS = ("servo_body", "servo_wrench", "servo_stiffness", "servo_damping", "servo_target_position",
                "servo_target_velocity", "servo_target_rotation", "servo_max")


class Assistance:
    """The curricula of ``skills`` (``curriculum``: one ``Curriculum`` for every skill, or {skill:
    Curriculum}; skills without one, or with one disabled, are never helped) over ``num_agents``
    agents of ``scene``, the servo on body ``pelvis``. ``controllers`` and ``assistants``: {skill:
    ...}; ``controller`` and ``assistant``: those of the starting skill ``skill`` (with one skill, the
    only ones). ``enabled``: whether any skill has a curriculum."""

    def __init__(self, curriculum, skills, skill, model, scene, num_agents, pelvis):
        tables = curriculum if isinstance(curriculum, dict) else {name: curriculum for name in skills}
        unknown = sorted(set(tables) - set(skills))
        if unknown:
            raise ValueError(f"curriculum for {unknown}, which this env's skills {list(skills)} do not include")
        self.skills, self.scene = tuple(skills), scene
        self.controllers, self.assistants = {}, {}
        for name in self.skills:
            table = tables.get(name)
            if table is not None and table.enabled:
                self.controllers[name] = GlobalCurriculumController(table, num_agents, name)
                self.assistants[name] = BalanceAssistant(model, scene, table, body=int(pelvis))
        self.enabled = bool(self.controllers)
        self.controller = self.assistant = None
        if self.enabled:
            first = skill if skill in self.controllers else next(iter(self.controllers))
            self.controller, self.assistant = self.controllers[first], self.assistants[first]
        self.in_force = np.zeros(num_agents)  # the scale each agent is helped at in this decision
        self.changes = []  # lesson changes not yet collected, each tagged with its env_step and skill

    def scales(self, time, agent_skill, since_switch):
        """Each agent's help scale (N,) at ``time`` s into its episode: its active skill's curriculum's
        (0 for a skill without one); for ``transition_seconds`` after a switch to a skill
        (``since_switch`` s ago), ``transition_boost`` times it, at most 1."""
        if len(self.skills) == 1:
            return self.controller.scales(time)
        scales = np.zeros(len(agent_skill))
        for s, name in enumerate(self.skills):
            if name in self.controllers:
                mine = agent_skill == s
                scales[mine] = self.controllers[name].scales(time)[mine]
                table = self.controllers[name].curriculum.table
                moving = mine & (since_switch < table["transition_seconds"])
                scales[moving] = np.minimum(1.0, table["transition_boost"] * scales[moving])
        return scales

    def apply(self, time, target, agent_skill, since_switch):
        """Set the servo of every agent for this decision: its active skill's assistant at its scale,
        toward the target speed ``target`` (m/s)."""
        if len(self.skills) == 1:
            self.in_force = self.controller.scales(time)
            self.assistant.set_forces(self.in_force, target)
            return
        # each assistant sets the servo of the whole scene, at scale 0 for the agents not in its skill;
        # its own agents' rows are kept (numpy over all agents, one call per skill)
        scales, scene, merged = self.scales(time, agent_skill, since_switch), self.scene, None
        self.in_force = scales
        for s, name in enumerate(self.skills):
            assistant = self.assistants.get(name)
            if assistant is None:
                continue
            mine = agent_skill == s
            scene.servo_max[:] = (assistant.max_torque, assistant.max_force)
            scene.servo_target_rotation[:] = np.eye(3)
            assistant.set_forces(np.where(mine, scales, 0.0), target)
            if merged is None:  # the first: every agent not assisted by a later one keeps these (off if not its own)
                merged = {field: getattr(scene, field).copy() for field in SERVO_FIELDS}
            else:
                for field in SERVO_FIELDS:
                    merged[field][mine] = getattr(scene, field)[mine]
        for field in SERVO_FIELDS:
            getattr(scene, field)[...] = merged[field]

    def charge(self, reward, episode_return, agent_skill):
        """The help's cost, ``help_cost`` · u per agent (u: ``BalanceAssistant.help_used`` of its active
        skill's assistant), taken from ``reward`` and ``episode_return`` in place; None (nothing
        taken) when no skill's curriculum charges for help."""
        if len(self.skills) == 1:
            if self.controller.curriculum.help_cost == 0.0:
                return None
            cost = self.controller.curriculum.help_cost * self.assistant.help_used(self.in_force)
        else:
            weights = [self.controllers[name].curriculum.help_cost if name in self.controllers else 0.0
                       for name in self.skills]
            if not any(weights):
                return None
            cost = np.zeros(len(reward))
            for s, name in enumerate(self.skills):
                if weights[s]:
                    mine = agent_skill == s
                    cost[mine] = weights[s] * self.assistants[name].help_used(self.in_force)[mine]
        reward -= cost
        episode_return -= cost
        return cost

    def add_decision(self, shares, agent_skill, dt, distance, reward, target):
        """Add this decision to each agent's share of its active skill, ``shares`` (N, skills, 4) in
        place: time (s), distance along +x (m), return, ∫ v̂ dt (m). Only with several skills."""
        agents = np.arange(len(agent_skill))
        mine = shares[agents, agent_skill]  # (N, 4), a copy
        mine += np.stack([np.full(len(agent_skill), dt), distance, reward, target * dt], axis=1)
        shares[agents, agent_skill] = mine

    def episodes_ended(self, agents, env_step, time_alive, distance, episode_return, target, shares):
        """Tell the curricula how each ended episode of ``agents`` went: with one skill its time alive,
        distance along +x, return and target speed (per agent arrays); with several, each skill its own
        share (``shares``) and mean target speed v̂ = ∫ v̂ dt / t. The lesson changes go to ``changes``."""
        if len(self.skills) == 1:
            name = self.skills[0]
            for k in agents:
                changes = self.controller.episode_ended(k, time_alive[k], distance[k], episode_return[k], target[k])
                self.changes += [dict(change, env_step=env_step, skill=name) for change in changes]
            return
        for s, name in enumerate(self.skills):
            controller = self.controllers.get(name)
            if controller is None:
                continue
            for k in agents[shares[agents, s, 0] > 0.0]:
                time, share_distance, share_return, target_time = shares[k, s]
                changes = controller.episode_ended(k, time, share_distance, share_return, target_time / time)
                self.changes += [dict(change, env_step=env_step, skill=name) for change in changes]

    def pop_changes(self):
        """The lesson changes since the last call (for ``curriculum.CurriculumMonitor``)."""
        changes, self.changes = self.changes, []
        return changes

    def state_dict(self):
        """The curricula's state: {"curriculum": the starting skill's (or None), "curricula": {skill: ...}}."""
        return {"curriculum": self.controller.state_dict() if self.controller is not None else None,
                "curricula": {name: controller.state_dict() for name, controller in self.controllers.items()}}

    def load_state_dict(self, state):
        if self.controller is not None and state.get("curriculum") is not None:
            self.controller.load_state_dict(state["curriculum"])
        for name, controller_state in (state.get("curricula") or {}).items():
            if name in self.controllers:
                self.controllers[name].load_state_dict(controller_state)
