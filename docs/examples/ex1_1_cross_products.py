"""Exercise 1.1: motion and force cross products (docs/notation.md, Conventions; RBDA eqs. 2.31-2.32).

A spatial motion vector is v = (ω; v_O): angular velocity ω (rad/s) first, then the linear velocity
v_O (m/s) of the body point at the origin. Its cross product with another motion vector m is the
rate at which m changes when it is carried along by the motion v:

    crm(v) = [ ω×    0  ]        v × m  = crm(v) @ m
             [ v_O×  ω× ]

and the force cross product is its negative transpose, for a force f = (n; f) (N m; N):

    crf(v) = -crm(v)ᵀ = [ ω×  v_O× ]        v ×* f = crf(v) @ f
                        [ 0    ω×  ]

where a× is the 3x3 matrix with a× @ b = np.cross(a, b). Every algorithm of the physics chapter
uses them: the velocity-product acceleration c = v × vJ, and the gyroscopic force v ×* I v of RNEA
and ABA.

Task: write ``crm(v)`` and ``crf(v)``. v: a sequence of 6 numbers (angular; linear). Each returns
a new (6, 6) float array. Check yourself: crm(v) @ v is zero, and m · (crf(v) @ f) = -(crm(v) @ m) · f.

Grade it:  edubiped grade 1.1 --path ~/my-answers    (your copy of this folder, made once with
           cp -r docs/examples ~/my-answers: edit and grade the copy, not the clone's files)
Plugged in: physics/reference.py's crm and crf are these two functions; your version can replace
them in ``reference.forward_kinematics``'s c_i = crm(v_i) @ vJ.
"""
import numpy as np


def crm(v):
    """The 6x6 motion cross-product matrix of v = (ω; v_O): crm(v) @ m = v × m."""
    raise NotImplementedError("Exercise 1.1: write crm(v) = [ω× 0; v_O× ω×]")


def crf(v):
    """The 6x6 force cross-product matrix of v = (ω; v_O): crf(v) @ f = v ×* f = -crm(v)ᵀ @ f."""
    raise NotImplementedError("Exercise 1.1: write crf(v) = -crm(v)ᵀ")


if __name__ == "__main__":
    v = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])           # spinning about z at 1 rad/s
    print(crm(v) @ [0.0, 0.0, 0.0, 1.0, 0.0, 0.0])          # a velocity along x turns toward y: [0 0 0 0 1 0]
