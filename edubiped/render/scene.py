"""SceneRenderer: draws the biped's collision shapes with pyvista, on screen or off screen.

Everything is built once in ``__init__``: the checkered ground, one mesh per shape in the shape's own
frame, the HUD text and the (empty) overlay arrows. A frame only moves things: each shape actor gets a
new ``user_matrix`` (world-from-shape pose), the overlay arrow meshes are refilled, the HUD text is reset
and the camera rig is translated to follow the pelvis. Nothing about the physics is imported here: the
scene is described by plain arrays (see :class:`SceneRenderer`).
"""
import numpy as np

from edubiped.render.headless import RenderUnavailable, ensure_offscreen_rendering, has_display, require_pyvista

# Shape kinds, the same values as physics.SPHERE, physics.CAPSULE, physics.BOX.
SPHERE, CAPSULE, BOX = 0, 1, 2

# One colour per body, cycled; chosen to read well on the grey checker ground.
BODY_PALETTE = [
    "#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1",
    "#ff9da7", "#9c755f", "#86bcb6", "#d37295", "#8cd17d", "#a0cbe8", "#ffbe7d",
]
CONTACT_COLOUR = "#ff3b1f"
ASSIST_COLOUR = "#c000c0"
TARGET_COLOUR = "#00a000"

AGENT_SPACING_M = 1.5  # agents stand side by side along +y, this far apart
NEWTONS_PER_METRE = 800.0  # force arrows: about one body weight of force is one metre long
CAMERA_SMOOTHING = 0.15  # fraction of the remaining distance the camera moves per frame
CAMERA_DIRECTION = np.array([0.45, -1.0, 0.25])  # from the focus towards the camera: front-left, raised
CAMERA_DIRECTION_ROW = np.array([1.0, -0.3, 0.3])  # several agents: face the row, so all are in view


def shape_mesh(pyvista, shape_type, size):
    """A surface mesh of one collision shape in the shape's own frame (capsule axis = local z)."""
    if shape_type == SPHERE:
        return pyvista.Sphere(radius=size[0], theta_resolution=20, phi_resolution=12)
    if shape_type == CAPSULE:
        radius, half_length = size[0], size[1]
        return pyvista.Capsule(
            center=(0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0), radius=radius,
            cylinder_length=2.0 * half_length, resolution=16,
        )
    if shape_type == BOX:
        hx, hy, hz = size
        return pyvista.Box(bounds=(-hx, hx, -hy, hy, -hz, hz))
    raise ValueError(f"unknown shape type {shape_type} (expected 0 sphere, 1 capsule, 2 box)")


def checker_ground(pyvista, size_m=400.0, square_m=1.0):
    """A flat z = 0 plane and a 2x2-texel checker texture repeated so that each square is square_m wide."""
    plane = pyvista.Plane(center=(0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0), i_size=size_m, j_size=size_m)
    plane.active_texture_coordinates = plane.active_texture_coordinates * (size_m / (2.0 * square_m))
    light, dark = [205, 205, 200], [150, 155, 160]
    texels = np.array([[light, dark], [dark, light]], dtype=np.uint8)
    texture = pyvista.Texture(texels)
    texture.repeat = True
    texture.interpolate = False  # crisp square edges
    return plane, texture


def pose_matrix(rotation, position):
    """The 4x4 homogeneous world-from-shape matrix."""
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = position
    return matrix


def format_hud(hud):
    """HUD lines from a dict: floats with two decimals, known keys with their units."""
    units = {"target_speed": "m/s", "speed": "m/s", "time": "s"}
    lines = []
    for key, value in hud.items():
        if isinstance(value, (float, np.floating)):
            text = f"{value:.2f}"
        else:
            text = str(value)
        unit = units.get(key)
        lines.append(f"{key.replace('_', ' ')}: {text}{' ' + unit if unit else ''}")
    return "\n".join(lines)


def _per_agent(points, vectors, num_agents):
    """Normalise optional overlay input to a list of (points (K, 3), vectors (K, 3)), one per agent.

    Accepts None, a pair of (K, 3) arrays (agent 0 only), (A, K, 3) arrays, or lists of per-agent arrays.
    """
    if points is None or vectors is None:
        return []
    if isinstance(points, np.ndarray) and points.ndim == 2 or np.ndim(points) == 1:
        points, vectors = [points], [vectors]
    pairs = []
    for agent, (p, v) in enumerate(zip(points, vectors)):
        if agent >= num_agents:
            break
        pairs.append((np.asarray(p, dtype=float).reshape(-1, 3), np.asarray(v, dtype=float).reshape(-1, 3)))
    return pairs


class SceneRenderer:
    """Draw num_agents copies of a set of collision shapes on a checkered ground.

    Parameters
    ----------
    shape_type : (S,) int, 0 sphere, 1 capsule, 2 box.
    shape_size : (S, 3) float, sphere (radius, 0, 0); capsule (radius, half_length, 0), axis along local z;
        box (half extents x, y, z).
    shape_body : (S,) int, the body carrying each shape; bodies get distinct colours.
    body_names : optional list of body names (shown nowhere yet; kept for labels and picking).
    num_agents : agents drawn side by side, AGENT_SPACING_M apart along +y (agent a is shifted by
        a * AGENT_SPACING_M; pass each agent's own world poses, all may start at the origin).
    off_screen : True renders into an off-screen buffer (headless); False opens a window (needs a display).
    """

    def __init__(self, shape_type, shape_size, shape_body, body_names=None, num_agents=1, off_screen=True,
                 window_size=(640, 480)):
        if off_screen:
            ensure_offscreen_rendering()
        elif not has_display():
            raise RenderUnavailable("no display for a live window (DISPLAY is not set); record instead: "
                                    "edubiped play --headless --record out.mp4")
        pyvista = require_pyvista()
        self.shape_type = np.asarray(shape_type, dtype=int)
        self.shape_size = np.asarray(shape_size, dtype=float).reshape(-1, 3)
        self.shape_body = np.asarray(shape_body, dtype=int)
        self.body_names = list(body_names) if body_names is not None else None
        self.num_agents = int(num_agents)
        self.num_shapes = len(self.shape_type)
        self.agent_offsets = np.zeros((self.num_agents, 3))
        self.agent_offsets[:, 1] = AGENT_SPACING_M * np.arange(self.num_agents)
        self.overlays_visible = {"contacts": True, "assist": True, "target": True}

        self.plotter = pyvista.Plotter(off_screen=off_screen, window_size=list(window_size))
        # Software GL (llvmpipe) is fill-rate bound: multisampling (pyvista's default is 8) costs about 3x.
        self.plotter.ren_win.SetMultiSamples(0)
        self.plotter.set_background("#dfe8f0", top="#8fb3d9")  # a sky gradient
        ground, checker = checker_ground(pyvista)
        # Unlit: the ground covers most pixels, and per-pixel lighting of it doubled the frame time.
        self.plotter.add_mesh(ground, texture=checker, lighting=False)

        # One actor per (agent, shape); the mesh stays in the shape frame and only user_matrix moves it.
        meshes = [shape_mesh(pyvista, t, s) for t, s in zip(self.shape_type, self.shape_size)]
        # Colour by rank among the bodies that carry shapes (joint-only bodies in between would
        # otherwise make far-apart bodies share a palette entry).
        body_rank = {body: rank for rank, body in enumerate(np.unique(self.shape_body))}
        colours = [BODY_PALETTE[body_rank[body] % len(BODY_PALETTE)] for body in self.shape_body]
        self.shape_actors = [
            [
                self.plotter.add_mesh(mesh.copy(), color=colour, smooth_shading=kind != BOX, specular=0.3)
                for mesh, colour, kind in zip(meshes, colours, self.shape_type)
            ]
            for _ in range(self.num_agents)
        ]

        # Overlay arrows: one PolyData per kind, refilled each frame.
        self._pyvista = pyvista
        self._arrow_geometry = pyvista.Arrow(tip_length=0.25, tip_radius=0.08, shaft_radius=0.03)
        self.overlay_meshes, self.overlay_actors = {}, {}
        for kind, colour in (("contacts", CONTACT_COLOUR), ("assist", ASSIST_COLOUR), ("target", TARGET_COLOUR)):
            mesh = self._arrow_geometry.copy()  # a placeholder: pyvista refuses empty meshes; hidden
            self.overlay_meshes[kind] = mesh
            self.overlay_actors[kind] = self.plotter.add_mesh(mesh, color=colour, lighting=False)
            self.overlay_actors[kind].visibility = False

        self.hud_actor = self.plotter.add_text("", position="upper_left", font_size=8, color="black")
        self.status_actor = self.plotter.add_text("", position="upper_right", font_size=8, color="#a00000")
        self.hud_text = ""
        self.key_table_actor = None  # added by show_key_table() in the live viewer

        self._camera_focus = None  # smoothed pelvis position the camera looks at
        row_width = AGENT_SPACING_M * (self.num_agents - 1)
        self._camera_distance = 4.5 + 0.95 * row_width
        self._camera_direction = CAMERA_DIRECTION if self.num_agents == 1 else CAMERA_DIRECTION_ROW
        self._has_shown = False

    # ----- per frame --------------------------------------------------------------------------------
    def update(self, shape_rotation, shape_position, root_position, hud=None, contact_points=None,
               contact_forces=None, assist_points=None, assist_forces=None, target_velocity=None):
        """Move the figure(s) to new poses and refresh HUD and overlays.

        shape_rotation (S, 3, 3) or (A, S, 3, 3); shape_position (S, 3) or (A, S, 3); root_position (3,) or
        (A, 3), the pelvis world position (camera follows agent 0). Optional overlays: contact and assist
        forces as points + force vectors in newtons ((K, 3) for agent 0, or per-agent lists), and the
        target velocity ((3,) or (A, 3), m/s) drawn as an arrow on the ground under each pelvis.
        """
        rotations = np.asarray(shape_rotation, dtype=float).reshape(-1, self.num_shapes, 3, 3)
        positions = np.asarray(shape_position, dtype=float).reshape(-1, self.num_shapes, 3)
        roots = np.asarray(root_position, dtype=float).reshape(-1, 3)
        if len(rotations) != self.num_agents:
            raise ValueError(f"got poses for {len(rotations)} agent(s); this renderer draws {self.num_agents} agents")

        for agent, actors in enumerate(self.shape_actors):
            offset = self.agent_offsets[agent]
            for shape, actor in enumerate(actors):
                actor.user_matrix = pose_matrix(rotations[agent, shape], positions[agent, shape] + offset)

        self._set_arrows("contacts", _per_agent(contact_points, contact_forces, self.num_agents),
                         1.0 / NEWTONS_PER_METRE)
        self._set_arrows("assist", _per_agent(assist_points, assist_forces, self.num_agents),
                         1.0 / NEWTONS_PER_METRE)
        if target_velocity is not None:
            velocities = np.asarray(target_velocity, dtype=float).reshape(-1, 3)
            ground_points = roots[: len(velocities)].copy()
            ground_points[:, 2] = 0.02  # just above the ground, under the pelvis
            self._set_arrows("target", [(ground_points[a:a + 1], velocities[a:a + 1])
                                        for a in range(len(velocities))], 1.0)
        else:
            self._set_arrows("target", [], 1.0)

        if hud is not None:
            self.set_hud(hud)
        self._follow(roots[0] + self.agent_offsets[0])

    def set_hud(self, hud):
        """Replace the HUD text (upper left) with the formatted dict."""
        self.hud_text = format_hud(hud)
        self.hud_actor.set_text("upper_left", self.hud_text)

    def set_status(self, text):
        """A short status line in the upper right (e.g. "paused")."""
        self.status_actor.set_text("upper_right", text)

    def show_key_table(self, text):
        """Show the player's key table in the lower left corner."""
        if self.key_table_actor is None:
            self.key_table_actor = self.plotter.add_text(text, position="lower_left", font_size=7, color="#203040")
        else:
            self.key_table_actor.set_text("lower_left", text)

    def set_key_table_visible(self, visible):
        if self.key_table_actor is not None:
            self.key_table_actor.visibility = bool(visible)

    def set_overlay_visible(self, kind, visible):
        """Show or hide one overlay kind: "contacts", "assist" or "target"."""
        self.overlays_visible[kind] = bool(visible)
        self.overlay_actors[kind].visibility = bool(visible) and self.overlay_meshes[kind].n_points > 0

    def _set_arrows(self, kind, pairs, metres_per_unit):
        """Refill one overlay's arrow mesh from per-agent (points, vectors) pairs."""
        points = [p + self.agent_offsets[a] for a, (p, v) in enumerate(pairs) if len(p)]
        vectors = [v for p, v in pairs if len(p)]
        mesh = self.overlay_meshes[kind]
        if not points:
            self.overlay_actors[kind].visibility = False
            return
        points, vectors = np.concatenate(points), np.concatenate(vectors)
        lengths = np.linalg.norm(vectors, axis=1) * metres_per_unit
        keep = lengths > 1e-3  # zero vectors have no direction
        if not keep.any():
            self.overlay_actors[kind].visibility = False
            return
        seeds = self._pyvista.PolyData(points[keep])
        seeds["vectors"] = vectors[keep]
        seeds["length"] = lengths[keep]
        arrows = seeds.glyph(orient="vectors", scale="length", factor=1.0, geom=self._arrow_geometry)
        mesh.copy_from(arrows)
        self.overlay_actors[kind].visibility = self.overlays_visible[kind]

    def _follow(self, pelvis):
        """Translate the camera rig with the smoothed pelvis, keeping any orbit/zoom the user made."""
        focus_target = pelvis.copy()
        focus_target[1] += 0.5 * AGENT_SPACING_M * (self.num_agents - 1)  # middle of the row of agents
        focus_target[2] = max(0.6, 0.8 * focus_target[2])  # a fallen pelvis should not drag the view into the floor
        camera = self.plotter.camera
        if self._camera_focus is None:
            self._camera_focus = focus_target
            direction = self._camera_direction / np.linalg.norm(self._camera_direction)
            camera.focal_point = tuple(focus_target)
            camera.position = tuple(focus_target + self._camera_distance * direction)
            camera.up = (0.0, 0.0, 1.0)
            camera.clipping_range = (0.05, 300.0)
            return
        step = CAMERA_SMOOTHING * (focus_target - self._camera_focus)
        self._camera_focus = self._camera_focus + step
        camera.focal_point = tuple(np.asarray(camera.focal_point) + step)
        camera.position = tuple(np.asarray(camera.position) + step)

    # ----- output -----------------------------------------------------------------------------------
    def frame(self):
        """Render and return the current image as an (H, W, 3) uint8 array."""
        if not self._has_shown:
            # The first show() realises the window; afterwards render() draws the scene.
            self.plotter.show(auto_close=False, interactive_update=not self.plotter.off_screen)
            self._has_shown = True
        self.plotter.render()
        return np.asarray(self.plotter.image)[:, :, :3]

    def show_live(self):
        """Draw into the live window and let it handle pending mouse and key events."""
        if not self._has_shown:
            self.plotter.show(auto_close=False, interactive_update=True)
            self._has_shown = True
        self.plotter.update(force_redraw=True)

    def window_closed(self):
        """True once the window was closed (by its close button or close())."""
        plotter = self.plotter
        return plotter is None or getattr(plotter, "_closed", False) or plotter.render_window is None

    def close(self):
        """Free the render window (safe to call twice)."""
        if self.plotter is not None:
            self.plotter.close()
            self.plotter = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
