"""Drop the biped from 5 cm with its drives holding the ready stance and watch it settle.

    python examples/drop_biped.py [--seconds 3]

Physics only: no learning, no rendering. Prints the pelvis height, the feet's contact forces and the
energy as the biped lands and comes to rest.
"""
import argparse

import physics
from edubiped import biped


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()

    model = biped.build()
    low, high = biped.action_ranges(model)
    stance = 0.5 * (low + high)  # what an action of 0 asks for
    scene = physics.make_scene(model, 1)
    scene.q[0] = biped.ready_stance(model, clearance=0.05)  # soles 5 cm above the ground
    scene.drive_target[0] = stance
    dt = model.dt_default
    weight = model.total_mass() * 9.81
    print(f"{'t (s)':>6} {'pelvis z (m)':>13} {'ground force / weight':>22} {'energy (J)':>11}")
    for step in range(int(round(args.seconds / dt / 8))):  # a line every 8 steps (40 ms)
        physics.step(model, scene, dt, 8)
        force = scene.contact_force[0, scene.contact_active[0], 2].sum()
        kinetic, potential = physics.energy(model, scene.q[0], scene.v[0])
        print(f"{scene.time[0]:6.2f} {scene.q[0, 2]:13.4f} {force / weight:22.3f} {kinetic + potential:11.2f}")
    if scene.status[0] != physics.OK:
        raise SystemExit("the simulation blew up")


if __name__ == "__main__":
    main()
