"""Instructor solution of Exercise 4.1 (the height and limb penalties), written out in full."""


def height(s, k):
    return -max(0.0, s.height_threshold - s.pelvis_height[k]) / s.height_threshold


def limb(s, k):
    return -min(0.5, 0.1 * abs(s.hip_pitch_velocity[k, 0] + s.hip_pitch_velocity[k, 1]))
