"""A synthetic stick figure in the renderer's scene format, for tests and the render benchmark.

It stands in for the real biped (``edubiped.biped``) where that is not needed or not available: a box
pelvis and torso, a sphere head, capsule thighs and shins and box feet, 9 bodies, one shape each.
"""
import numpy as np

from edubiped.render.scene import BOX, CAPSULE, SPHERE

BODY_NAMES = ("pelvis", "torso", "head", "left_thigh", "right_thigh", "left_shin", "right_shin",
              "left_foot", "right_foot")
SHAPE_TYPE = np.array([BOX, BOX, SPHERE, CAPSULE, CAPSULE, CAPSULE, CAPSULE, BOX, BOX])
SHAPE_SIZE = np.array([
    [0.12, 0.15, 0.07], [0.10, 0.14, 0.20], [0.10, 0.0, 0.0],
    [0.06, 0.16, 0.0], [0.06, 0.16, 0.0], [0.05, 0.16, 0.0], [0.05, 0.16, 0.0],
    [0.10, 0.05, 0.03], [0.10, 0.05, 0.03],
])
SHAPE_BODY = np.arange(9)
STANDING_POSITION = np.array([
    [0.0, 0.0, 0.98], [0.0, 0.0, 1.27], [0.0, 0.0, 1.58],
    [0.0, 0.10, 0.72], [0.0, -0.10, 0.72], [0.0, 0.10, 0.30], [0.0, -0.10, 0.30],
    [0.04, 0.10, 0.03], [0.04, -0.10, 0.03],
])
LEG_SHAPES = {3: +1, 4: -1, 5: +1, 6: -1}  # thighs and shins; sign = swing phase


def stick_figure_shapes():
    """(shape_type, shape_size, shape_body, body_names) of the stick figure."""
    return SHAPE_TYPE.copy(), SHAPE_SIZE.copy(), SHAPE_BODY.copy(), list(BODY_NAMES)


def rotation_about_y(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def stick_figure_poses(time_s=0.0, speed=0.0, swing=0.0):
    """World (R (S, 3, 3), p (S, 3)) of the figure walking along +x at speed, legs swinging by swing rad."""
    rotation = np.tile(np.eye(3), (len(SHAPE_TYPE), 1, 1))
    position = STANDING_POSITION.copy()
    position[:, 0] += speed * time_s
    for shape, side in LEG_SHAPES.items():
        rotation[shape] = rotation_about_y(side * swing * np.sin(2.0 * np.pi * time_s))
    return rotation, position
