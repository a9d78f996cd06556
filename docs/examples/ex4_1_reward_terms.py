"""Exercise 4.1: two reward terms, the height and limb penalties (docs/environment.md, Reward;
edubiped/envs/rewards.py; the seed paper's eq. 3).

A skill's reward is r_k = Σ_term weight_term · term(s, k): each term is a small function of a
``RewardState`` s (arrays with one entry per agent) and an agent index k, and returns agent k's
signed contribution, a float: bonuses ≥ 0, penalties ≤ 0.

    height:  -D_h = -max(0, h_threshold - h_pelvis) / h_threshold
             h_pelvis = s.pelvis_height[k] (m), h_threshold = s.height_threshold (m, one number):
             0 while the pelvis is above the threshold, down to -1 when it touches the ground.
    limb:    -D_limb = -min(0.5, 0.1 |q̇_hip,left + q̇_hip,right|)
             q̇_hip = s.hip_pitch_velocity[k, 0] and [k, 1] (rad/s): 0 when the legs swing in
             anti-phase (opposite rates), at most 0.5.

Task: write ``height(s, k)`` and ``limb(s, k)``; each returns a Python float.

Plugged in: your terms can train. Paste one into edubiped/envs/rewards.py under ``@reward_term``
with a name of its own (``my_height``), then weigh it in a training TOML's [env.reward] table (the
table replaces the skill's weights: copy ``rewards.WALK``'s, with ``my_height = 1.0`` in place of
``height``) and ``edubiped train``; or compare now:

    import numpy as np
    from edubiped.envs.rewards import TERMS, standing_state
    s = standing_state(2, pelvis_height=np.array([0.9, 0.4]), hip_pitch_velocity=np.array([[1.0, -1.0], [3.0, 4.0]]))
    print(height(s, 1), TERMS["height"](s, 1), limb(s, 1), TERMS["limb"](s, 1))   # -0.5 twice, -0.5 twice

Grade it:  edubiped grade 4.1 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""


def height(s, k):
    """-max(0, h_threshold - h_pelvis) / h_threshold for agent k (module docstring)."""
    raise NotImplementedError("Exercise 4.1: write the height penalty -max(0, h_threshold - h) / h_threshold")


def limb(s, k):
    """-min(0.5, 0.1 |q̇_hip,left + q̇_hip,right|) for agent k (module docstring)."""
    raise NotImplementedError("Exercise 4.1: write the limb penalty -min(0.5, 0.1 |q̇_left + q̇_right|)")
