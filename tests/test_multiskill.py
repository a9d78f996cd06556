"""Multi-skill learning (seed paper §5.5, docs/multiskill.md): skills per agent in the env, the
ControllerAgent's inputs and timed switches, per-skill policies trained in conjunction, the setups,
checkpoints that hold every policy, and the one-line errors."""
import copy
import math

import numpy as np
import pytest
import torch

from edubiped.config import ConfigError, load_config
from edubiped.envs import BipedVecEnv, OBSERVATION_SLICES
from edubiped.envs.controller import ControllerAgent, HeuristicInput, PlayerInput, foot_event
from edubiped.envs.skills import SKILL_TABLE, Skill, add_skill
from edubiped.rl import multiskill
from edubiped.rl import ppo
from edubiped.rl.checkpoints import load_checkpoint
from edubiped.rl.multiskill import check_multiskill, make_multiskill_trainer, skills_at
from edubiped.rl.metrics import MetricsLog
from edubiped.rl.training import train_run

TARGET = OBSERVATION_SLICES["target_velocity"]
TINY = ["env.num_agents=4", "ppo.buffer_size=128", "ppo.batch_size=64", "ppo.num_layers=1", "ppo.hidden_units=16",
        "ppo.max_steps=100000", "run.threads=1", "curriculum.enabled=false"]


def tiny_config(*extra):
    return load_config("multiskill", TINY + list(extra))


def tiny_trainer(*extra, seed=0):
    config = tiny_config(*extra)
    return make_multiskill_trainer(multiskill.make_multiskill_env(config, seed=seed), config, seed=seed)


class FakeEnv:
    """What a ControllerAgent needs of an env: skills, agent_skill, set_skill, feet_contact."""

    def __init__(self, n, skills=("stand", "walk"), control_dt=0.1):
        self.num_envs, self.skills, self.control_dt = n, tuple(skills), control_dt
        self.agent_skill = np.zeros(n, np.int64)
        self.target = np.zeros(n)
        self.feet_contact = np.zeros((n, 2), bool)

    def set_skill(self, agents, skill, target_velocity=None):
        self.agent_skill[agents] = self.skills.index(skill)
        self.set_target_velocity(target_velocity, agents)

    def set_target_velocity(self, speed, agents):
        self.target[agents] = speed


# -- the env: per-agent skills ---------------------------------------------------------------------
def test_each_agent_is_rewarded_and_terminated_by_its_own_skill_and_a_switch_does_not_reset():
    """Agents 0, 1 walk and stand in one env: each gets exactly what a single-skill env gives it
    (same seeds and actions); then a switch keeps the state and the episode's clock."""
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (25, 2, 14))
    both = BipedVecEnv(2, skill="walk", skills=("walk", "stand"))
    both.set_skill([1], "stand")
    obs_both, _ = both.reset(seed=5)
    single = {name: BipedVecEnv(2, skill=name) for name in ("walk", "stand")}
    obs_single = {name: env.reset(seed=5)[0] for name, env in single.items()}
    assert np.array_equal(obs_both[0], obs_single["walk"][0]) and np.array_equal(obs_both[1], obs_single["stand"][1])
    for a in actions:
        obs_both, reward, terminated, _, info = both.step(a)
        for k, name in enumerate(("walk", "stand")):
            obs, r, term, _, single_info = single[name].step(a)
            assert np.array_equal(obs_both[k], obs[k]) and reward[k] == r[k] and terminated[k] == term[k]
            for term_name, value in single_info["reward_terms"].items():
                assert info["reward_terms"][term_name][k] == value[k]
    assert sum(info["reward_terms"].values())[1] == pytest.approx(reward[1], abs=1e-5)
    time_before, q_before = info["time"].copy(), both.scene.q.copy()
    both.set_skill([0], "stand", target_velocity=0.0)
    assert list(both.active_skills()) == ["stand", "stand"]
    assert np.array_equal(both.scene.q, q_before)  # no reset
    assert both.observation()[0, TARGET][0] == 0.0
    _, _, _, _, info = both.step(np.zeros((2, 14)))
    assert np.allclose(info["time"], time_before + both.control_dt)  # the episode goes on


def test_an_env_of_one_skill_is_the_same_as_before_skills_per_agent():
    """skills=("walk",) is the default: every agent walking in a two-skill env gives the same
    numbers as the walk env (the kernels' per-skill tables, indexed by skill 0)."""
    rng = np.random.default_rng(1)
    envs = [BipedVecEnv(3, skill="walk"), BipedVecEnv(3, skill="walk", skills=("walk", "stand"))]
    outs = [env.reset(seed=2)[0] for env in envs]
    assert np.array_equal(*outs)
    for _ in range(15):
        a = rng.uniform(-1, 1, (3, 14))
        (o1, r1, t1, _, i1), (o2, r2, t2, _, i2) = (env.step(a) for env in envs)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(t1, t2)
        assert all(np.array_equal(i1["reward_terms"][n], i2["reward_terms"][n]) for n in i1["reward_terms"])


# -- the inputs ----------------------------------------------------------------------------------
def test_player_input_maps_the_speed_axis_to_a_skill_and_a_target():
    player = PlayerInput(("stand", "walk"), stand_threshold=0.2)
    assert player.choose(0.0) == ("stand", 0.0)
    assert player.choose(0.15) == ("stand", 0.0)
    assert player.choose(-0.5) == ("stand", 0.0)  # nothing walks backwards: the nearest range is stand's
    assert player.choose(1.0) == ("walk", 1.0)
    assert player.choose(0.3) == ("walk", SKILL_TABLE["walk"].speed_range[0])  # into walk's range
    assert player.choose(3.0) == ("walk", SKILL_TABLE["walk"].speed_range[1])
    add_skill(Skill("test_backwards", reward=SKILL_TABLE["walk"].reward, target_velocity=-0.5,
                    speed_range=(-0.8, -0.3), termination_height=0.55, termination_angle=60.0, curriculum="walk"))
    try:
        player = PlayerInput(("stand", "walk", "test_backwards"))
        assert player.choose(-0.5) == ("test_backwards", -0.5)
        assert player.choose(-2.0) == ("test_backwards", -0.8)
        assert player.choose(0.9) == ("walk", 0.9)
    finally:
        SKILL_TABLE.pop("test_backwards")
        multiskill_defaults = __import__("edubiped.envs.skills", fromlist=["ENV_DEFAULTS"]).ENV_DEFAULTS
        multiskill_defaults.pop("test_backwards")


def test_player_input_switches_the_agents_and_steers_their_speed():
    env = FakeEnv(3)
    player = PlayerInput(env.skills)
    controller = ControllerAgent(env, player)
    controller.start()
    player.speed = 1.1
    assert controller.decide().all() and list(env.agent_skill) == [1, 1, 1] and np.allclose(env.target, 1.1)
    player.speed = 0.8
    assert not controller.decide().any() and np.allclose(env.target, 0.8)  # same skill: only the speed
    player.speed = 0.0
    assert controller.decide().all() and list(env.agent_skill) == [0, 0, 0]


@pytest.mark.parametrize("scope", ["per_agent", "global"])
def test_the_heuristic_switches_with_probability_p_per_decision(scope):
    """Switches per decision (per agent, or per decision for all) match p within 4 standard errors."""
    p, n, decisions = 0.05, 200, 400
    env = FakeEnv(n)
    controller = ControllerAgent(env, HeuristicInput(env.skills, p, seed=3), scope=scope)
    controller.start()
    switched = np.array([controller.decide() for _ in range(decisions)])
    if scope == "per_agent":
        trials, rate = n * decisions, switched.mean()
    else:  # all together, or none
        assert np.all(switched.all(axis=1) | ~switched.any(axis=1))
        assert np.all(env.agent_skill == env.agent_skill[0])
        trials, rate = decisions, switched[:, 0].mean()
    assert abs(rate - p) < 4 * math.sqrt(p * (1 - p) / trials), rate


def test_heuristic_targets_come_from_the_new_skills_speed_range():
    env = FakeEnv(500)
    controller = ControllerAgent(env, HeuristicInput(env.skills, 1.0, seed=0))
    controller.start()
    controller.decide()
    assert np.all(env.agent_skill == 1)
    low, high = SKILL_TABLE["walk"].speed_range
    assert np.all((env.target >= low) & (env.target <= high)) and np.ptp(env.target) > 0.5 * (high - low)
    controller.decide()
    assert np.all(env.agent_skill == 0) and np.all(env.target == 0.0)


def test_a_timed_switch_waits_for_the_foot_event_and_times_out():
    env = FakeEnv(2, control_dt=0.1)
    player = PlayerInput(env.skills, speed=1.0)
    controller = ControllerAgent(env, player, switch_at="left_touchdown", switch_timeout=0.35)
    controller.start()
    switched = []
    for decision in range(6):
        if decision == 2:  # agent 0's left foot lands; agent 1's feet stay in the air
            env.feet_contact[0, 0] = True
        switched.append(controller.decide().copy())
    switched = np.array(switched)
    assert switched[:, 0].tolist() == [False, False, True, False, False, False]  # at its foot event
    assert switched[:, 1].tolist() == [False, False, False, False, True, False]  # after 0.35 s: 4 waits of 0.1 s
    assert controller.switches == 2 and controller.timed_out == 1
    assert list(env.agent_skill) == [1, 1]


def test_foot_events():
    before = np.array([[False, False], [True, False], [False, True], [True, True]])
    now = np.array([[True, False], [True, True], [True, True], [True, True]])
    assert foot_event("left_touchdown", before, now).tolist() == [True, False, True, False]
    assert foot_event("right_touchdown", before, now).tolist() == [False, True, False, False]
    assert foot_event("touchdown", before, now).tolist() == [True, True, True, False]
    assert foot_event("double_support", before, now).tolist() == [False, True, True, True]
    assert foot_event("none", before, now).all()


# -- training in conjunction ------------------------------------------------------------------------
def test_each_policy_learns_only_from_its_own_skills_steps_and_a_switch_is_a_bootstrapped_truncation(monkeypatch):
    trainer = tiny_trainer("multiskill.switch_probability=0.1")
    grids, batches = [], []
    collect = trainer.collect
    before_update = []  # the policies as they were when they valued the rollout
    monkeypatch.setattr(trainer, "collect", lambda steps: grids.append(collect(steps))
                        or before_update.append(copy.deepcopy(trainer.policies)) or grids[-1])
    update = ppo.ppo_update
    monkeypatch.setattr(ppo, "ppo_update", lambda model, *args, **kw: batches.append((model, args[1]))
                        or update(model, *args, **kw))
    trainer.train_one_update()
    grid = grids[0]
    skill, owner = grid["skill"], grid["owner"]
    assert torch.equal(owner, skill)  # one policy per skill: the active skill's acts
    assert len(batches) == 2
    for p, (model, batch) in enumerate(batches):
        policy = trainer.policies[p]
        assert model is policy.model
        mask = owner == p
        assert batch["obs"].shape[0] == int(mask.sum()) > 0
        # its batch is exactly its own steps (the normaliser was updated after, so undo that with the rows)
        assert torch.equal(batch["actions"], grid["actions"][mask])

    # the hand-overs: a segment end, never a termination; the next state is the same (no reset), seen
    # by the old policy with its own target and by the new one with the new target
    t_k = [(t, k) for t in range(skill.shape[0] - 1) for k in range(skill.shape[1]) if skill[t + 1, k] != skill[t, k]]
    switches = [(t, k) for t, k in t_k if not grid["segment_ends"][t, k] or not grid["terminated"][t, k]]
    assert switches, "no switch in the rollout"
    n = skill.shape[1]
    seen = dict(zip(grid["bootstrap_index"].tolist(), grid["bootstrap_obs"]))  # s_{t+1} as the old policy saw it
    advantages, _ = ppo.compute_gae(grid["scaled_rewards"], grid["values"], grid["next_values"], grid["terminated"],
                                    grid["segment_ends"], trainer.ppo["gamma"], trainer.ppo["lambd"])
    gamma = trainer.ppo["gamma"]
    for t, k in switches:
        assert grid["segment_ends"][t, k] and not grid["terminated"][t, k]
        old, new = seen[t * n + k], grid["raw_obs"][t + 1, k]
        rest = torch.ones(old.shape[0], dtype=torch.bool)
        rest[TARGET] = False
        assert torch.equal(old[rest], new[rest]) and not torch.equal(old, new)
        policy = before_update[0][int(owner[t, k])]
        v_next = policy.model.value(policy.normalizer.normalize(old[None]))[0].detach()
        assert float(grid["next_values"][t, k]) == pytest.approx(float(v_next), abs=1e-5)
        expected = grid["scaled_rewards"][t, k] + gamma * grid["next_values"][t, k] - grid["values"][t, k]
        assert float(advantages[t, k]) == pytest.approx(float(expected), abs=1e-5)


def test_the_baseline_is_one_policy_for_every_skill_and_a_switch_ends_no_segment():
    trainer = tiny_trainer("multiskill.policy=\"shared\"", "multiskill.switch_probability=0.2")
    assert trainer.names == ("shared",) and len(trainer.policies) == 1
    grid = trainer.collect(40)
    assert torch.all(grid["owner"] == 0) and grid["switches"] > 0
    skill = grid["skill"]
    changed = skill[1:] != skill[:-1]  # switched after step t (40 steps: no time limit, no horizon cut)
    assert changed.any()
    assert not torch.any(grid["segment_ends"][:-1][changed] & ~grid["terminated"][:-1][changed])


def test_each_setup_schedules_the_skills_it_should():
    table = tiny_config()["multiskill"]
    together = dict(table, setup="together")
    assert skills_at(together, 0) == skills_at(together, 10**9) == ("stand", "walk")
    staged = dict(table, setup="staged", staged_skills=["walk"], stage_steps=1000)
    assert skills_at(staged, 0) == skills_at(staged, 999) == ("walk",)
    assert skills_at(staged, 1000) == ("stand", "walk")
    one = dict(table, setup="one_at_a_time", stage_steps=1000)
    assert [skills_at(one, s) for s in (0, 999, 1000, 5000)] == [("stand",), ("stand",), ("walk",), ("walk",)]
    # in a trainer: only the scheduled skill's policy acts and learns; then every agent moves on
    trainer = tiny_trainer("multiskill.setup=\"one_at_a_time\"", "multiskill.stage_steps=128",
                           "multiskill.switch_probability=0.5")  # a round: 128 steps per policy in play
    row = trainer.train_one_update()
    assert (row["stand/learned_steps"], row["walk/learned_steps"], row["switches"]) == (128, 0, 0)
    row = trainer.train_one_update()
    assert (row["stand/learned_steps"], row["walk/learned_steps"], row["switches"]) == (0, 128, 0)
    staged = tiny_trainer("multiskill.setup=\"staged\"", "multiskill.stage_steps=128", "multiskill.switch_probability=0.1")
    row = staged.train_one_update()
    assert (row["stand/learned_steps"], row["walk/learned_steps"]) == (0, 128)
    row = staged.train_one_update()  # then both: 128 steps per policy in play
    assert row["env_steps"] == 128 + 256 and row["stand/learned_steps"] > 0 and row["walk/learned_steps"] > 0


def test_a_checkpoint_holds_every_policy_and_resumes_exactly(tmp_path):
    config = tiny_config("ppo.max_steps=768", "curriculum.enabled=true", "multiskill.switch_probability=0.05")
    straight = train_run(config, tmp_path / "straight", echo=lambda line: None)
    train_run(config, tmp_path / "resumed", echo=lambda line: None, stop_after_updates=2)
    data = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "latest.pt")
    assert set(data["policies"]) == {"stand", "walk"} and data["updates"] == 2
    resumed = train_run(config, tmp_path / "resumed", resume=True, echo=lambda line: None)
    assert resumed.env_steps == straight.env_steps == 768
    for a, b in zip(straight.policies, resumed.policies):
        for (name, x), (_, y) in zip(a.model.state_dict().items(), b.model.state_dict().items()):
            assert torch.equal(x, y), (a.name, name)
        assert torch.equal(a.normalizer.mean, b.normalizer.mean)
    rows = [MetricsLog(tmp_path / run / "metrics.csv").load().rows for run in ("straight", "resumed")]
    drop = ("rollout_seconds", "update_seconds", "steps_per_second", "wall_seconds")
    def same(row):  # NaN (no episode ended in an update) compares equal to NaN here
        return {k: "nan" if isinstance(v, float) and v != v else v for k, v in row.items() if k not in drop}

    assert [same(r) for r in rows[0]] == [same(r) for r in rows[1]]
    policies = multiskill.load_skill_policies(tmp_path / "resumed")
    assert set(policies) == {"stand", "walk"} and policies["walk"] is not policies["stand"]


def test_policies_start_from_a_single_skill_run_or_another_multi_skill_run(tmp_path):
    from edubiped.rl.training import train_run

    # without walk.toml's gait clock, as multiskill.toml: the same observation
    single = load_config("walk", [t for t in TINY if not t.startswith("multiskill")]
                         + ["ppo.max_steps=256", "env.gait_period=0.0"])
    train_run(single, tmp_path / "walk-run", echo=lambda line: None, make_plots_at_end=False)
    walk_weights = load_checkpoint(tmp_path / "walk-run" / "checkpoints" / "latest.pt")["policies"]["walk"]["model"]
    config = tiny_config("ppo.max_steps=256")
    lines = []
    trainer = train_run(config, tmp_path / "start", initialize_from=[f"walk={tmp_path / 'walk-run'}"],
                                              echo=lines.append, stop_after_updates=0)
    walk, stand = (trainer.policies[trainer.names.index(name)] for name in ("walk", "stand"))
    assert all(torch.equal(walk.model.state_dict()[k], v) for k, v in walk_weights.items())
    assert not torch.equal(stand.model.state_dict()["actor_mean.0.weight"], walk_weights["actor_mean.0.weight"])
    assert any("initialised the walk policy" in line for line in lines)
    train_run(config, tmp_path / "both", echo=lambda line: None)  # a finished multi-skill run
    again = train_run(config, tmp_path / "again", echo=lambda line: None, stop_after_updates=0,
                                            initialize_from=[f"stand={tmp_path / 'both'}"])
    saved = load_checkpoint(tmp_path / "both" / "checkpoints" / "latest.pt")["policies"]["stand"]["model"]
    stand_again = again.policies[again.names.index("stand")].model.state_dict()
    assert all(torch.equal(stand_again[k], v) for k, v in saved.items())
    for bad, message in (("walk", r"takes POLICY=RUN, e\.g\. walk=results/walk-3M, with POLICY one of"),
                         (f"jump={tmp_path / 'walk-run'}", r"POLICY one of"),
                         (f"walk={tmp_path / 'nowhere'}", r"no run or checkpoint at")):
        with pytest.raises(ValueError, match=message):
            multiskill.initialize_policies(trainer, [bad])


def test_a_skills_policy_is_exported_from_a_multi_skill_run_and_acts_the_same(tmp_path):
    from edubiped.rl.checkpoints import CheckpointError, export_policy, load_policy

    train_run(tiny_config("ppo.max_steps=256"), tmp_path / "both", echo=lambda line: None)
    assert (tmp_path / "both" / "plots" / "skills.png").stat().st_size > 0  # the curves, per skill and policy
    export_policy(tmp_path / "both", tmp_path / "stand.pt", "latest", skill="stand")
    exported, in_run = load_policy(tmp_path / "stand.pt"), multiskill.load_skill_policies(tmp_path / "both")["stand"]
    obs = np.random.default_rng(0).normal(size=(5, in_run.metadata["obs_dim"])).astype(np.float32)
    assert exported.metadata["skill"] == "stand"
    assert np.array_equal(exported.act(obs, deterministic=True), in_run.act(obs, deterministic=True))
    # its configuration is the stand's single-skill run: the env it acted in, no [multiskill]
    config = exported.metadata["config"]
    assert "multiskill" not in config and config["env"]["skill"] == "stand"
    with pytest.raises(CheckpointError, match=r"multi-skill run: name the skill to export, one of stand, walk"):
        export_policy(tmp_path / "both", tmp_path / "x.pt", "latest")


def test_a_skill_exported_alone_gets_its_skill_env_and_a_turn_rate_of_0_where_another_turns():
    from edubiped.rl.checkpoints import single_skill_config

    config = {"env": {"skill": "stand", "gait_period": 1.0}, "ppo": {},
              "multiskill": {"skills": ["stand", "walk"], "skill_env": {
                  "walk": {"reward": "joystick", "turn_rate": [-0.7, 0.7]}, "stand": {"reward": "upright_stand"}}}}
    walk, stand = single_skill_config(config, "walk"), single_skill_config(config, "stand")
    assert walk == {"env": {"skill": "walk", "gait_period": 1.0, "reward": "joystick", "turn_rate": [-0.7, 0.7]},
                    "ppo": {}}
    assert stand["env"] == {"skill": "stand", "gait_period": 1.0, "reward": "upright_stand", "turn_rate": 0.0}
    still = dict(config, multiskill={"skills": ["stand", "walk"], "skill_env": {}})
    assert "turn_rate" not in single_skill_config(still, "stand")["env"]  # nothing turns: no turn input


# -- bad input: one line naming the culprit and what is valid --------------------------------------
def test_bad_input_is_one_line_naming_it_and_what_is_valid():
    env = BipedVecEnv(2, skill="walk", skills=("walk", "stand"))
    with pytest.raises(ValueError, match=r"unknown skill 'jump'; valid skills: walk, stand"):
        env.set_skill([0], "jump")
    with pytest.raises(ValueError, match=r"unknown skill 'jump'"):
        BipedVecEnv(2, skill="walk", skills=("walk", "jump"))
    with pytest.raises(ConfigError, match=r"multiskill.switch_probability = 1.5 is out of range; valid: a float in \[0, 1\]"):
        tiny_config("multiskill.switch_probability=1.5")
    with pytest.raises(ConfigError, match=r"switch probability -0.1 is not valid; valid: a number in \[0, 1\]"):
        HeuristicInput(("stand", "walk"), -0.1)
    with pytest.raises(ConfigError, match=r"unknown skill 'jump'; valid skills: walk, stand"):
        check_multiskill(tiny_config('multiskill.skills=["stand", "jump"]'))
    with pytest.raises(ConfigError, match=r"staged_skills names 'walk', which has no policy; valid: .*\(stand\)"):
        check_multiskill(tiny_config('multiskill.skills=["stand"]', 'multiskill.staged_skills=["walk"]'))
    with pytest.raises(ConfigError, match=r"unknown foot event 'heel'; valid: none, touchdown, left_touchdown"):
        check_multiskill(tiny_config('multiskill.switch_at="heel"'))
    with pytest.raises(ConfigError, match=r"foot event 'heel' is not valid; valid: none, touchdown"):
        ControllerAgent(FakeEnv(2), PlayerInput(("stand", "walk")), switch_at="heel")
    for error in (ValueError, ConfigError):
        try:
            tiny_config("multiskill.switch_probability=2")
        except error as caught:
            assert "\n" not in str(caught)


def test_a_switch_gets_extra_help_for_its_transition_then_the_lessons():
    import numpy as np

    from curriculum import Curriculum
    from edubiped.envs import BipedVecEnv

    table = {"enabled": True, "lessons": [0.4, 0.0], "milestone_time": 3600.0, "transition_seconds": 0.3,
             "transition_boost": 2.0}
    env = BipedVecEnv(2, skills=("walk", "stand"), curriculum=Curriculum(table))
    env.reset(seed=0)
    zeros = np.zeros((2, env.single_action_space.shape[0]))
    env.step(zeros)
    assert np.allclose(env.assist_scales(), 0.4)  # no switch: the lesson's help
    env.set_skill([1], "stand" if env.active_skills()[1] == "walk" else "walk")
    seen = []
    for _ in range(round(0.6 / env.control_dt)):
        info = env.step(zeros)[-1]
        seen.append(info["assist_scale"].copy())
    seen = np.array(seen)
    window = round(0.3 / env.control_dt)
    assert np.allclose(seen[:, 0], 0.4)  # the agent that kept its skill
    assert np.allclose(seen[: window - 1, 1], 0.8) and np.allclose(seen[window + 1:, 1], 0.4)  # boosted, then not


def test_a_linear_sigma_schedule_runs_over_the_runs_steps_for_every_policy():
    trainer = tiny_trainer('ppo.log_std_schedule="linear"', "ppo.init_log_std=-1.0", "ppo.final_log_std=-3.0",
                           "ppo.max_steps=1024")
    trainer.train_one_update()  # rolls out at step 0, then the run has its first steps
    steps = trainer.env_steps
    trainer.train_one_update()
    for policy in trainer.policies:
        assert not policy.model.log_std.requires_grad
        assert torch.allclose(policy.model.log_std, torch.tensor(-1.0 - 2.0 * steps / 1024))


def test_each_policy_may_have_its_own_ppo_keys_and_run_wide_keys_are_refused():
    from edubiped.rl.checkpoints import network_shape

    trainer = tiny_trainer("multiskill.policy_ppo={stand={num_layers=2, hidden_units=8, num_epoch=2}}")
    stand, walk = (trainer.policies[trainer.names.index(name)] for name in ("stand", "walk"))
    assert network_shape(stand.model.state_dict()) == (2, 8) and stand.ppo["num_epoch"] == 2
    assert network_shape(walk.model.state_dict()) == (1, 16) and walk.ppo["num_epoch"] == 3
    for bad, message in (("{jump={num_layers=2}}", r"policy_ppo names 'jump', which is not a policy of this run; "
                                                   r"valid: stand, walk"),
                         ("{stand={gamma=0.9}}", r"policy_ppo.stand.gamma: gamma is the run's, one for every policy"),
                         ("{stand={num_layer=2}}", r"unknown key ppo.num_layer; valid \[ppo\] keys"),
                         ("{stand={num_layers=0}}", r"ppo.num_layers = 0 is out of range"),
                         ("{stand=3}", r"multiskill.policy_ppo = \{'stand': 3\} is not valid; valid: a table of tables")):
        with pytest.raises(ConfigError, match=message):
            check_multiskill(tiny_config(f"multiskill.policy_ppo={bad}"))


def test_a_policy_without_a_clock_starts_a_clocked_run_acting_as_before(tmp_path):
    """--initialize-from stand=RUN where RUN observed no gait clock and this run does: the clock's
    inputs join with zero weights, so its actions and values are the same; a network of another
    shape is a one-line error that says which policy_ppo would fit."""
    from edubiped.envs.observations import OBSERVATION_SIZE
    from edubiped.rl.checkpoints import CheckpointError, load_policy
    from edubiped.rl.training import train_run

    clockless = load_config("stand", [t for t in TINY if not t.startswith("multiskill")] + ["ppo.max_steps=128"])
    train_run(clockless, tmp_path / "stand-run", echo=lambda line: None, make_plots_at_end=False)
    trainer = train_run(tiny_config("env.gait_period=1.0"), tmp_path / "clocked",
                                              initialize_from=[f"stand={tmp_path / 'stand-run'}"],
                                              echo=lambda line: None, stop_after_updates=0)
    stand = trainer.policies[trainer.names.index("stand")]
    assert trainer.obs_dim == OBSERVATION_SIZE + 2
    before = load_policy(tmp_path / "stand-run")
    obs = np.random.default_rng(0).normal(size=(6, trainer.obs_dim)).astype(np.float32)
    with torch.no_grad():
        ours = stand.normalizer.normalize(torch.from_numpy(obs))
        theirs = before.normalizer.normalize(torch.from_numpy(obs[:, :OBSERVATION_SIZE]))
        assert torch.allclose(stand.model.actor_mean(ours), before.model.actor_mean(theirs), atol=1e-6)
        assert torch.allclose(stand.model.value(ours), before.model.value(theirs), atol=1e-6)
    # the other way (a clocked policy into an env without a clock) is refused, saying what would fit
    from edubiped.rl.checkpoints import check_compatible

    with pytest.raises(CheckpointError, match=r"expects observations of size 120, but this env gives 118 \(it was "
                                              r"trained with env.gait_period = 1: add --set env.gait_period=1\)"):
        check_compatible({"obs_dim": 120, "act_dim": 14, "config": {"env": {"gait_period": 1.0}}}, 118, 14, path="x")
    with pytest.raises(CheckpointError, match=r"holds a network of 1 layers of 16, this one has 2 of 8: set "
                                              r"multiskill.policy_ppo.stand = \{num_layers = 1, hidden_units = 16\}"):
        train_run(tiny_config("env.gait_period=1.0", "multiskill.policy_ppo={stand={num_layers=2, "
                                                    "hidden_units=8}}"), tmp_path / "other-shape",
                                        initialize_from=[f"stand={tmp_path / 'stand-run'}"], echo=lambda line: None,
                                        stop_after_updates=0)
