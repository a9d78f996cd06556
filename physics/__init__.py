"""physics: a readable reduced-coordinate articulated-body solver in NumPy and Numba.

Knows nothing of reinforcement learning or of any particular character.
Spatial vectors are stored (angular; linear), as in Featherstone's book; see docs/notation.md.
"""
