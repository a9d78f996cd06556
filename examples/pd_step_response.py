"""Tune a PD drive: the step response of the biped's knee, held in the air, for a few damping gains.

    python examples/pd_step_response.py [--kp 1200] [--zeta 0.1 0.3 0.7 1.0] [--step 0.5]
                                        [--seconds 1.0] [--out pd_step_response.png] [--quick]

What it shows. The knee drive of edubiped.biped (stable PD, docs/physics.md §8) turns the shin and
foot below it, here on their own: one hinge with the shin's and foot's mass and the knee's inertia
about its axis, taken from the biped model (CRBA's M_kk at the neutral pose, plus the joint's
armature), its passive damping b, hung from a heavy base, no gravity and no ground (the leg held in
the air). At t = 0 the target jumps from 0 to --step rad and ``physics.step`` integrates at the
biped's time step. The drive's torque bound (250 N m on the knee) is off, so the response is the
linear one below; with the bound on, a stiff drive's first torque kp·step saturates.

The drive on a hinge of inertia I is a mass-spring-damper, I q̈ + (kd + b) q̇ + kp q = kp q̄, with

    natural frequency   ω_n = sqrt(kp / I)                  (rad/s)
    damping ratio       ζ   = (kd + b) / (2 sqrt(kp I))     (dimensionless)
    overshoot           exp(-π ζ / sqrt(1 - ζ²))            (fraction of the step, for ζ < 1; none for ζ >= 1)

ζ < 1 rings (underdamped), ζ = 1 is the fastest response without overshoot (critical damping), and
ζ > 1 creeps (overdamped). For each --zeta the script sets kd = 2 ζ sqrt(kp I) - b, and adds the
biped's own knee gains (kp 1200, kd 120) as the last curve.

What you should see. A table, one row per gain: kd, ζ, ω_n, the overshoot the formula predicts, the
same formula with stable PD's extra damping, the measured overshoot, the 10-90% rise time, the 2%
settling time and the angle at the end; and a PNG of the angle against time (docs/physics.md §8
shows it). The measured overshoot is below the plain formula's (50% against 73% at ζ = 0.1):
stable PD evaluates the spring at the end of the step, q + dt q̇⁺, which adds dt·kp to the damping;
with kd + b + dt·kp in ζ the formula predicts 49%. The biped's own knee gains are overdamped in the
air (ζ ≈ 2.5); on the ground the same drive moves much of the body's weight, a far larger effective
inertia, and ζ falls.
--quick simulates 0.4 s (enough to see every overshoot) and writes the same kind of figure.
"""
import argparse
import math
import sys

import numpy as np

import physics
from edubiped import biped

BASE_MASS = 1.0e4  # kg: the "thigh" the hinge hangs from; heavy enough that its recoil is negligible
SETTLE_BAND = 0.02  # the settling time is when the angle last enters ±2% of the step


def knee_in_the_air(kp, kd):
    """(model, I): one hinge about y carrying the biped's left shin and foot (neutral pose, ankle at 0)
    with drive gains kp (N m/rad), kd (N m s/rad); I is its inertia about the hinge with armature (kg m²)."""
    leg = biped.build()
    tree = leg.tree
    knee = leg.dof_index("knee_left")
    shin, foot = leg.body_index("shin_left"), leg.body_index("foot_left")
    # The ankle's bodies have no offset from the shin's end (r_tree of the split joint bodies), so in
    # the shin frame the foot's centre of mass is the ankle position plus its own com.
    ankle_offset = sum(tree.r_tree[b] for b in range(shin + 1, foot + 1))
    mass = tree.mass[shin] + tree.mass[foot]
    com = (tree.mass[shin] * tree.com[shin] + tree.mass[foot] * (ankle_offset + tree.com[foot])) / mass
    inertia_about_axis = physics.crba(leg, leg.neutral_configuration())[knee, knee]  # shin + foot, kg m²
    # Parallel axis: the inertia about the com that gives the same inertia about the hinge axis (y).
    about_com = inertia_about_axis - mass * (com[0] ** 2 + com[2] ** 2)
    builder = physics.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    builder.add_root("thigh", mass=BASE_MASS, inertia=np.eye(3) * BASE_MASS * 0.01)
    builder.add_body("shin_and_foot", parent="thigh", axes=[(0, 1, 0)], joint_names=["knee"], mass=mass,
                     com=com, inertia=np.eye(3) * about_com, stiffness=kp, damping_drive=kd,
                     damping=tree.damping[knee], armature=tree.armature[knee])
    return builder.build(), inertia_about_axis + tree.armature[knee]


def step_response(kp, kd, step, seconds, dt):
    """(t (s), angle (rad)) of the hinge after its target jumps from 0 to ``step`` at t = 0."""
    model, _ = knee_in_the_air(kp, kd)
    scene = physics.make_scene(model)
    scene.drive_target[0, 0] = step
    hinge = model.nq - 1  # the only joint angle, after the base's position and quaternion
    times, angles = [0.0], [scene.q[0, hinge]]
    for _ in range(int(round(seconds / dt))):
        physics.step(model, scene, dt)
        times.append(scene.time[0])
        angles.append(scene.q[0, hinge])
    if scene.status[0] != physics.OK:
        raise SystemExit(f"the simulation blew up at kp {kp:g}, kd {kd:g}")
    return np.array(times), np.array(angles)


def measure(times, angles, step):
    """(overshoot as a fraction of the step, 10-90% rise time s, 2% settling time s; NaN if never)."""
    overshoot = max(0.0, angles.max() / step - 1.0)
    above_10, above_90 = np.flatnonzero(angles >= 0.1 * step), np.flatnonzero(angles >= 0.9 * step)
    rise = times[above_90[0]] - times[above_10[0]] if len(above_90) else math.nan
    outside = np.flatnonzero(np.abs(angles - step) > SETTLE_BAND * abs(step))
    settle = times[outside[-1] + 1] if len(outside) and outside[-1] + 1 < len(times) else (
        0.0 if not len(outside) else math.nan)
    return overshoot, rise, settle


def predicted_overshoot(zeta):
    return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta ** 2)) if zeta < 1.0 else 0.0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kp", type=float, default=1200.0, help="stiffness, N m/rad (the biped's knee: 1200)")
    parser.add_argument("--zeta", type=float, nargs="+", default=[0.1, 0.3, 0.7, 1.0],
                        help="damping ratios to try; kd = 2 zeta sqrt(kp I) - b")
    parser.add_argument("--step", type=float, default=0.5, help="the target's jump, rad")
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--out", default="pd_step_response.png", help="the figure (PNG)")
    parser.add_argument("--quick", action="store_true", help="0.4 s of simulation (the test suite's run)")
    args = parser.parse_args()
    if args.quick:
        args.seconds = 0.4
    problems = [f"--kp {args.kp:g} (valid: > 0)"] * (args.kp <= 0) + \
               [f"--zeta {z:g} (valid: > 0)" for z in args.zeta if z <= 0] + \
               [f"--step {args.step:g} (valid: not 0)"] * (args.step == 0) + \
               [f"--seconds {args.seconds:g} (valid: > 0)"] * (args.seconds <= 0)
    if problems:
        sys.exit(f"error: {problems[0]}")
    if not args.out.lower().endswith(".png"):
        sys.exit(f"error: --out {args.out!r} must end in .png")

    leg = biped.build()
    dt = leg.dt_default
    passive = leg.tree.damping[leg.dof_index("knee_left")]
    _, inertia = knee_in_the_air(args.kp, 0.0)
    knee_kp, knee_kd = biped.JOINTS["knee"][3:5]
    gains = [(args.kp, 2.0 * z * math.sqrt(args.kp * inertia) - passive, f"ζ = {z:g}") for z in args.zeta]
    gains.append((knee_kp, knee_kd, "the biped's knee"))
    print(f"knee in the air: I = {inertia:.3f} kg m² about the hinge, passive damping b = {passive:g} N m s/rad, "
          f"dt = {dt * 1000:g} ms, step {args.step:g} rad")
    print(f"{'kp':>6} {'kd':>7} {'zeta':>5} {'w_n rad/s':>9} {'overshoot: predicted':>20} {'with dt kp':>10} "
          f"{'measured':>8} {'rise s':>7} {'settle s':>8} {'final rad':>9}")
    curves = []
    for kp, kd, label in gains:
        if kd < 0:
            sys.exit(f"error: {label} needs kd {kd:.1f} < 0 (the passive damping alone gives more); use a larger --zeta")
        zeta = (kd + passive) / (2.0 * math.sqrt(kp * inertia))
        zeta_stable_pd = (kd + passive + dt * kp) / (2.0 * math.sqrt(kp * inertia))  # the spring at q - dt q̇⁺
        times, angles = step_response(kp, kd, args.step, args.seconds, dt)
        overshoot, rise, settle = measure(times, angles, args.step)
        print(f"{kp:6.0f} {kd:7.1f} {zeta:5.2f} {math.sqrt(kp / inertia):9.1f} {100 * predicted_overshoot(zeta):19.1f}% "
              f"{100 * predicted_overshoot(zeta_stable_pd):9.1f}% {100 * overshoot:7.1f}% {rise:7.3f} {settle:8.3f} {angles[-1]:9.4f}")
        curves.append((times, angles, f"{label}: kp {kp:g}, kd {kd:.0f}"))
    plot(curves, args.step, inertia, args.out)
    print(f"figure: {args.out}")


def plot(curves, step, inertia, path):
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    from edubiped.files import atomic_write

    figure, axes = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    for times, angles, label in curves:
        axes.plot(times, angles, label=label, linewidth=1.4)
    axes.axhline(step, color="grey", linestyle="--", linewidth=0.8)
    axes.axhspan(step * (1 - SETTLE_BAND), step * (1 + SETTLE_BAND), color="grey", alpha=0.15, linewidth=0)
    axes.set_xlabel("time (s)")
    axes.set_ylabel("knee angle (rad)")
    axes.set_title(f"Stable-PD step response of the knee in the air (I = {inertia:.3f} kg m²)", fontsize=10)
    axes.legend(fontsize=8, loc="lower right")
    axes.grid(alpha=0.3)
    figure.tight_layout()
    atomic_write(path, lambda temporary: figure.savefig(temporary, format="png"))
    plt.close(figure)


if __name__ == "__main__":
    main()
