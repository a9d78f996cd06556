"""Instructor solution of Exercise 1.1 (motion and force cross products), written out in full."""
import numpy as np


def skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def crm(v):
    v = np.asarray(v, dtype=float)
    omega, v_origin = skew(v[:3]), skew(v[3:])
    return np.block([[omega, np.zeros((3, 3))], [v_origin, omega]])


def crf(v):
    return -crm(v).T
