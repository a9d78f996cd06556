"""The gait figures (edubiped.biped.gait) on made-up footfalls whose answers are known, and on the
real biped standing still."""
import math

import numpy as np

from edubiped.biped.gait import GaitRecorder, episode_figures


def footfalls(pattern, repeat):
    """(T, 2) feet down from a string per decision: L, R, B (both) or - (none)."""
    codes = {"L": (1, 0), "R": (0, 1), "B": (1, 1), "-": (0, 0)}
    return np.array([codes[c] for c in pattern * repeat], bool)


def figures(down, dt=0.1, height=0.95):
    return episode_figures(np.full(len(down), height), down, np.ones((len(down), 3)), dt=dt, standing_height=1.0)


def test_a_symmetric_walk():
    f = figures(footfalls("LLBRRB", 10))  # a stride of 0.6 s: 1.67 touchdowns per second per foot
    assert f["alternation"] == 1.0 and f["flight_fraction"] == 0.0
    assert math.isclose(f["double_support"], 1 / 3)
    assert math.isclose(f["strides_per_second_left"], 10 / 6.0) and math.isclose(f["strides_per_second_right"], 10 / 6.0)
    assert math.isclose(f["phase_mean"], 0.5) and f["phase_std"] == 0.0 and f["step_asymmetry"] == 0.0
    assert math.isclose(f["pelvis_height_ratio"], 0.95) and np.allclose(f["abs_torque"], 1.0)


def test_a_limp_a_hop_and_a_shuffle_show():
    limp = figures(footfalls("LLLLRR", 10))  # left steps of 0.4 s, right of 0.2 s
    assert math.isclose(limp["phase_mean"], 4 / 6) and math.isclose(limp["step_asymmetry"], abs(4 - 2) / 3)
    hop = figures(footfalls("BB--", 10))  # both feet together, then both in the air
    assert math.isclose(hop["flight_fraction"], 0.5) and hop["alternation"] == 0.0
    shuffle = figures(footfalls("LR", 30), dt=0.03)  # the untrained shuffle: a touchdown every decision
    assert shuffle["strides_per_second_left"] > 15


def test_the_biped_standing_still_takes_no_steps():
    from edubiped.envs import BipedVecEnv

    env = BipedVecEnv(2, skill="stand", config={"episode_steps": 80})
    env.reset(seed=0)
    recorder = GaitRecorder(env)
    done = np.zeros(2, bool)
    while not done.all():
        _, _, terminated, truncated, info = env.step(np.zeros((2, env.single_action_space.shape[0])))
        done = terminated | truncated
        recorder.record(env, info, done)
    f = recorder.figures()
    # a foot may leave the ground for a decision as the stance settles: no steps, nearly always both down
    assert len(recorder.episodes) == 2 and f["strides_per_second_left"] < 0.5 and f["flight_fraction"] < 0.05
    assert f["double_support"] > 0.95 and 0.95 < f["pelvis_height_ratio"] < 1.05
    assert set(f["mean_abs_torque"]) == set(env.model.actuated_names)
