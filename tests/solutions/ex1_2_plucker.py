"""Instructor solution of Exercise 1.2 (Plücker transforms), written out in full."""
import numpy as np


def skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def plux(E, r):
    E = np.asarray(E, dtype=float)
    return np.block([[E, np.zeros((3, 3))], [-E @ skew(r), E]])


def force_transform(X):
    X = np.asarray(X, dtype=float)
    E, lower_left = X[:3, :3], X[3:, :3]  # lower_left = -E r×
    return np.block([[E, lower_left], [np.zeros((3, 3)), E]])
