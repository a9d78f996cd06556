"""Drop the biped from 5 cm with its drives holding the ready stance, watch it settle, record a GIF.

    python examples/drop_biped.py [--seconds 3] [--gif drop.gif] [--png drop.png] [--size 480 360] [--quick]

What it shows. Physics only, no learning: ``physics.step`` with the biped's drives (stable PD)
holding the ready stance, what an action of 0 asks for, the soles 5 cm above the ground at t = 0.
The biped falls, the contact impulses catch it (docs/physics.md §9) and it comes to rest standing.
With --gif the fall is drawn off screen by pyvista (edubiped.render.scene.SceneRenderer, the renderer
of ``edubiped play``; the render extra and off-screen OpenGL, docs/rendering.md), one frame every
40 ms, with the contact forces as red arrows (one body weight is about 0.8 m long); --png writes
three of those frames side by side: the start, the first frame on the ground and the last
(docs/biped.md shows it).

What you should see. A line every 40 ms: the pelvis height, the vertical ground force as a fraction
of the body weight and the energy (kinetic + potential). The force is 0 in the air, above 1 at the
impact (the feet stop the fall), then 1.000: at rest the ground carries exactly the weight. The
energy drops once, at the impact (contact with friction is inelastic), and then stays nearly constant
(the drives hold the pose, passive damping takes a little). A last line sums it up: when the feet
landed, where the pelvis came to rest and the energy the landing took; with --gif, the file and its
frame count (and the PNG). --quick simulates 0.5 s (it is at rest by 0.2 s) and records a 160 x 120 GIF.
"""
import argparse
import sys

import numpy as np

import physics
from edubiped import biped

STEPS_PER_LINE = 8  # 8 steps of 5 ms: a line (and a GIF frame) every 40 ms, 25 frames per second


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--gif", help="record the drop to this GIF (needs the render extra and off-screen GL)")
    parser.add_argument("--png", help="write the start, the landing and the end side by side to this PNG")
    parser.add_argument("--size", type=int, nargs=2, default=(480, 360), metavar=("WIDTH", "HEIGHT"),
                        help="GIF frame size in pixels")
    parser.add_argument("--quick", action="store_true", help="0.5 s and 160 x 120 frames (the test suite's run)")
    args = parser.parse_args()
    if args.quick:
        args.seconds, args.size = 0.5, (160, 120)
    if not args.seconds >= 0.04:
        sys.exit(f"error: --seconds {args.seconds:g} is too short; give at least 0.04 (one line of 40 ms)")
    if min(args.size) < 16:
        sys.exit(f"error: --size {args.size[0]} {args.size[1]} is too small; give at least 16 x 16 pixels")

    model = biped.build()
    low, high = biped.action_ranges(model)
    scene = physics.make_scene(model, 1)
    scene.q[0] = biped.ready_stance(model, clearance=0.05)  # soles 5 cm above the ground
    scene.drive_target[0] = 0.5 * (low + high)  # what an action of 0 asks for
    dt = model.dt_default
    weight = model.total_mass() * 9.81
    if args.png and not args.png.lower().endswith(".png"):
        sys.exit(f"error: --png {args.png!r} must end in .png")
    renderer, recorder = open_renderer(model, args.gif, args.size) if args.gif or args.png else (None, None)
    energies, landed_at = [sum(physics.energy(model, scene.q[0], scene.v[0]))], None
    strip = []  # the PNG's frames: the start, the landing, the end
    try:
        if renderer is not None:
            frame = draw(renderer, model, scene)
            record(recorder, frame)
            strip.append(frame)
        print(f"{'t (s)':>6} {'pelvis z (m)':>13} {'ground force / weight':>22} {'energy (J)':>11}")
        for _ in range(int(round(args.seconds / dt / STEPS_PER_LINE))):
            physics.step(model, scene, dt, STEPS_PER_LINE)
            if scene.status[0] != physics.OK:
                raise SystemExit("the simulation blew up")
            force = scene.contact_force[0, scene.contact_active[0], 2].sum()
            energies.append(sum(physics.energy(model, scene.q[0], scene.v[0])))
            landing = landed_at is None and force > 0.0
            if landing:
                landed_at = scene.time[0]
            print(f"{scene.time[0]:6.2f} {scene.q[0, 2]:13.4f} {force / weight:22.3f} {energies[-1]:11.2f}")
            if renderer is not None:
                frame = draw(renderer, model, scene)
                record(recorder, frame)
                if landing:
                    strip.append(frame)
        if args.png:
            write_strip(args.png, strip + [frame])
        if recorder is not None:
            recorder.close()  # the GIF appears under its name only now, whole
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    finally:
        if renderer is not None:
            renderer.close()
    landing = f"landed by t = {landed_at:.2f} s" if landed_at is not None else "still in the air"
    print(f"summary: {landing}, pelvis at rest at z = {scene.q[0, 2]:.3f} m, ground force / weight "
          f"{force / weight:.3f}, energy {energies[0]:.1f} J -> {energies[-1]:.1f} J "
          f"({energies[0] - energies[-1]:.1f} J taken by the landing and damping)")
    if args.png:
        print(f"png: {args.png}, {len(strip) + 1} frames side by side")
    if recorder is not None:
        print(f"gif: {args.gif}, {recorder.frame_count} frames of {args.size[0]} x {args.size[1]} at "
              f"{1.0 / (dt * STEPS_PER_LINE):g} fps")


def open_renderer(model, gif, size):
    """(SceneRenderer, Recorder for ``gif`` or None), or exit with the one-line reason rendering cannot work."""
    from edubiped.render.headless import RenderUnavailable
    from edubiped.render.player import model_shape_arrays
    from edubiped.render.recorder import Recorder, check_video_path

    try:
        if gif and check_video_path(gif) != ".gif":
            raise ValueError(f"--gif {gif!r} must end in .gif")
        from edubiped.render.scene import SceneRenderer

        shape_type, shape_size, shape_body, body_names = model_shape_arrays(model)
        renderer = SceneRenderer(shape_type, shape_size, shape_body, body_names, window_size=tuple(size))
        return renderer, Recorder(gif, fps=1.0 / (model.dt_default * STEPS_PER_LINE)) if gif else None
    except (RenderUnavailable, ValueError) as error:
        sys.exit(f"error: cannot render: {error}")


def record(recorder, frame):
    if recorder is not None:
        recorder.add(frame)


def write_strip(path, frames):
    """The frames side by side, a 4-pixel white gap between them, as one PNG (written whole or not at all)."""
    import imageio.v2 as imageio

    from edubiped.files import atomic_write

    gap = np.full((frames[0].shape[0], 4, 3), 255, np.uint8)
    strip = np.concatenate([part for frame in frames for part in (frame, gap)][:-1], axis=1)
    atomic_write(path, lambda temporary: imageio.imwrite(temporary, strip, format="png"))


def draw(renderer, model, scene):
    """The frame of copy 0 now: the shapes where the physics has them, the contact forces as arrows."""
    rotation, position = physics.shape_poses(model, scene.q[0])
    active = scene.contact_active[0]
    renderer.update(rotation, position, root_position=scene.q[0, :3], hud={"time": float(scene.time[0])},
                    contact_points=scene.contact_point[0, active], contact_forces=scene.contact_force[0, active])
    return np.ascontiguousarray(renderer.frame())


if __name__ == "__main__":
    main()
