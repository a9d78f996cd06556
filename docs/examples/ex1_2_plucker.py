"""Exercise 1.2: a Plücker transform and its force twin (docs/notation.md, Conventions; RBDA eq. 2.24).

Frame B sits at position r (m, in A's coordinates) and its axes are turned so that E (3x3) takes a
vector's A coordinates to its B coordinates (E = Rᵀ for the world-from-body rotation R of B). A
motion vector m = (ω; v_O) in A coordinates is, in B coordinates,

    ω_B = E ω,    v_B = E (v_O - r × ω)        that is    X = B_X_A = [  E      0 ]
                                                                    [ -E r×   E ]

(the linear part changes because B's origin is elsewhere: a spin about A's origin moves B's origin).
A force f = (n; f) transforms with X* = X⁻ᵀ = [E  -E r×; 0  E] (the moment changes, the force not),
so that the power m · f is the same in both frames: (X m) · (X* f) = m · f.

Task: write ``plux(E, r)``: the 6x6 Plücker transform from E (3, 3) and r (3,) (m); and
``force_transform(X)``: the 6x6 X* = X⁻ᵀ of a Plücker transform X, from its blocks (E is X's top-left
block and E r× is minus its lower-left block), without a general matrix inverse.

Plugged in: ``physics.reference.plux`` is this function; ``ModelBuilder`` builds every X_tree with it.

Grade it:  edubiped grade 1.2 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import numpy as np


def plux(E, r):
    """X = B_X_A = [E 0; -E r× E]: E (3, 3) rotates A coordinates into B's, r (3,) is B's origin in A (m)."""
    raise NotImplementedError("Exercise 1.2: write plux(E, r) = [E 0; -E r× E]")


def force_transform(X):
    """X* = X⁻ᵀ = [E -E r×; 0 E] of a Plücker transform X = [E 0; -E r× E] (6, 6), from its blocks."""
    raise NotImplementedError("Exercise 1.2: write force_transform(X) = [E -E r×; 0 E]")


if __name__ == "__main__":
    X = plux(np.eye(3), [1.0, 0.0, 0.0])                    # B one metre along A's x
    print(X @ [0.0, 0.0, 1.0, 0.0, 0.0, 0.0])               # spin about A's z: B's origin moves along +y
