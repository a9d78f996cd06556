"""Exercise 3.1: where is the foot? Forward kinematics of one leg of the biped (docs/biped.md,
"Frames and conventions" and "Bodies, joints and drives"; docs/physics.md §2 for the formulas).

The biped (``edubiped.biped.build()``) is a tree of 15 bodies: the pelvis (the free root), the
torso, and for each leg three link frames of the hip (pitch, roll, yaw), the thigh, the shin, one
link frame of the ankle (pitch) and the foot (roll). Each body's frame sits at the joint that
carries it, and in the neutral pose (every angle 0) it is aligned with the world.

Walk from the pelvis down to the foot, without 6x6 matrices, with world-from-body rotations R
(3x3) and world positions p (3,) of each body's origin (m):

    pelvis (body 0):  R_0 = R(quaternion q[3:7]),   p_0 = q[0:3]          (w, x, y, z; metres)
    body i:           R_i = R_λ(i) E_treeᵢᵀ R(a_i, θ_i),    p_i = p_λ(i) + R_λ(i) r_treeᵢ

where λ(i) = tree.parent[i]; E_tree[i] (3x3) and r_tree[i] (3,) (m) place body i's joint frame
in its parent's frame (E_tree is a coordinate rotation, the transpose of a world-from-body one);
a_i = tree.joint_axis[i] is the hinge's unit axis; θ_i = q[tree.q_index[i]] its angle (rad); and
R(a, θ) = I + sin θ a× + (1 - cos θ) a× a× (Rodrigues). Find the chain with tree.parent, from
``model.body_index(foot)`` up to the root.

Task: write ``foot_pose(model, q, foot="foot_left")`` -> (R (3, 3), p (3,)): the foot's frame
(at the ankle, 7.5 cm above the sole) in the world. You may use ``physics.reference.rotation`` and
``quaternion_rotation``, but not the package's forward kinematics (``physics.body_poses``,
``physics.reference.forward_kinematics``).

Check yourself, at the neutral pose:

    from edubiped.biped import build
    model = build()
    print(foot_pose(model, model.neutral_configuration())[1])       # [0.    0.09  0.076]

Plugged in: sit the biped's pelvis at the right height for a pose, so its feet touch the ground:
with the knees bent by 0.6 rad (q[12] and q[18]; ``model.dof_names``), lower q[2] by the left foot's
height above 0.075 m.

Grade it:  edubiped grade 3.1 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import numpy as np


def foot_pose(model, q, foot="foot_left"):
    """(R (3, 3) world-from-foot rotation, p (3,) the foot frame's world position in m) at q (nq,)."""
    raise NotImplementedError("Exercise 3.1: write foot_pose(model, q, foot) by walking the leg's chain")
