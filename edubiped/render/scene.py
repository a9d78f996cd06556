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

# Force arrows (contact and assistant forces): length ℓ = min(ℓ_W |F| / W, ℓ_max), with W the body
# weight in newtons. The biped's legs are about 0.85 m long and it is about 1.6 m tall (60.4 kg, so
# W ≈ 590 N): one body weight draws 0.45 m, about half a leg, so a standing biped's two feet show two
# arrows of about 0.2 m, and an impact of several body weights stops at 0.6 m, well under its height.
FORCE_ARROW_BODY_WEIGHT_M = 0.45  # m drawn for one body weight of force
FORCE_ARROW_MAX_M = 0.6  # m: the longest force arrow (touchdown impacts reach several body weights)
DEFAULT_BODY_WEIGHT_N = 600.0
ARROW_SHAFT_RADIUS_M, ARROW_TIP_RADIUS_M, ARROW_TIP_LENGTH_M = 0.012, 0.03, 0.07  # every arrow's thickness  # W when the scene is not told (the biped: 60.4 kg x 9.81 m/s²)
CONTACT_SMOOTHING = 0.35  # α: the weight of a frame's contact force in its arrow's running average
CAMERA_SMOOTHING = 0.15  # fraction of the remaining distance the camera moves per frame
# From the focus towards the camera: a 3/4 side view (35° from the side, ahead of the biped, which
# walks along +x), raised 12°, so both legs and the swing of each step read.
CAMERA_DIRECTION = np.array([np.sin(np.radians(35.0)), -np.cos(np.radians(35.0)), np.tan(np.radians(12.0))])
CAMERA_DIRECTION_ROW = np.array([1.0, -0.3, 0.3])  # several agents: face the row, so all are in view
CAMERA_DISTANCE_M = 4.2  # the 1.6 m biped fills about 70% of the frame's height (30° view angle)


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


def checker_ground(pyvista, size_m=400.0, square_m=1.0, texels_per_square=32):
    """A flat z = 0 plane and a checker texture (2 x 2 squares of texels_per_square texels) repeated so
    that each square is square_m wide. Mipmapped: without it the far squares alias into a flickering
    moiré (multisampling is off, see SceneRenderer); they fade to grey instead."""
    plane = pyvista.Plane(center=(0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0), i_size=size_m, j_size=size_m)
    plane.active_texture_coordinates = plane.active_texture_coordinates * (size_m / (2.0 * square_m))
    light, dark = np.array([212, 212, 206], np.uint8), np.array([160, 165, 170], np.uint8)
    cells = np.indices((2 * texels_per_square, 2 * texels_per_square)) // texels_per_square
    texels = np.where(((cells[0] + cells[1]) % 2 == 0)[..., None], light, dark).astype(np.uint8)
    texture = pyvista.Texture(texels)
    texture.repeat = True
    texture.interpolate = True
    texture.mipmap = True  # without: 2.4 s a frame in llvmpipe
    # VTK's default (4x) anisotropic filtering made a frame 10x slower in llvmpipe (0.22 s vs 0.02 s).
    texture.SetMaximumAnisotropicFiltering(1.0)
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


def _metres_per_metre_per_second(velocities):
    """The target velocity arrow: 1 m long per m/s."""
    return np.linalg.norm(velocities, axis=1)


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


def force_arrow_lengths(forces, body_weight_n=DEFAULT_BODY_WEIGHT_N):
    """The drawn length (m) of each force arrow, (K,) from forces (K, 3) in N:
    ℓ = min(ℓ_W |F| / W, ℓ_max), ℓ_W = FORCE_ARROW_BODY_WEIGHT_M, ℓ_max = FORCE_ARROW_MAX_M, W the body
    weight (N)."""
    magnitudes = np.linalg.norm(np.asarray(forces, dtype=float).reshape(-1, 3), axis=1)
    return np.minimum(FORCE_ARROW_BODY_WEIGHT_M * magnitudes / float(body_weight_n), FORCE_ARROW_MAX_M)


def resultant_per_body(points, forces, shape_position, shape_body):
    """One arrow per body in contact instead of one per contact point (a box foot flat on the ground
    has four): each point goes to the body of the nearest shape centre; a body's arrow is the
    resultant F = Σ F_i at its centre of pressure p = Σ w_i p_i / Σ w_i, w_i = max(F_i,z, 0) (the
    normal force; the plain mean where every w_i is 0). points, forces (K, 3); shape_position (S, 3)
    of the same agent; shape_body (S,). Returns (bodies (B,), points (B, 3), forces (B, 3))."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    forces = np.asarray(forces, dtype=float).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0, int), points, forces
    nearest = np.argmin(np.linalg.norm(points[:, None, :] - np.asarray(shape_position)[None, :, :], axis=2), axis=1)
    body = np.asarray(shape_body)[nearest]
    centres, resultants = [], []
    for b in np.unique(body):
        mine = body == b
        weights = np.maximum(forces[mine, 2], 0.0)
        if weights.sum() <= 0.0:
            weights = np.ones(int(mine.sum()))
        centres.append(weights @ points[mine] / weights.sum())
        resultants.append(forces[mine].sum(axis=0))
    return np.unique(body), np.array(centres), np.array(resultants)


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
    body_weight_n : W (N), the scale of the force arrows (``force_arrow_lengths``).
    contact_smoothing : α, the weight of a frame's contact force in the arrow's running average
        (``_smoothed_contacts``); 1 draws each frame's force as it is.

    The force arrows (contacts, assistant) are drawn in a second layer on top of the figure: a ground
    reaction force starts under a foot and points up through the foot and shin, which would hide it.
    """

    def __init__(self, shape_type, shape_size, shape_body, body_names=None, num_agents=1, off_screen=True,
                 window_size=(640, 480), body_weight_n=DEFAULT_BODY_WEIGHT_N, contact_smoothing=CONTACT_SMOOTHING):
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
        self._drawn_lengths = {}  # kind -> (K,) m, the arrows of the last frame
        self.contact_smoothing = float(contact_smoothing)
        self._contact_average = {}  # (agent, body) -> (centre of pressure (3,), averaged force (3,) N)
        self.body_weight_n = float(body_weight_n)

        self.plotter = pyvista.Plotter(off_screen=off_screen, window_size=list(window_size))
        # Software GL (llvmpipe) is fill-rate bound: multisampling (pyvista's default is 8) costs about 3x.
        self.plotter.ren_win.SetMultiSamples(0)
        self.plotter.set_background("#dfe8f0", top="#8fb3d9")  # a sky gradient
        ground, checker = checker_ground(pyvista)
        # Unlit: the ground covers most pixels, and per-pixel lighting of it doubled the frame time.
        self.plotter.add_mesh(ground, texture=checker, lighting=False)
        self._set_lights(pyvista)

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
        # A soft blob shadow under each pelvis: it sets the figure on the ground (real shadow maps
        # cost too much in software GL).
        blob = pyvista.Disc(center=(0.0, 0.0, 0.0), inner=0.0, outer=1.0, normal=(0.0, 0.0, 1.0), c_res=40)
        blob.scale([0.32, 0.22, 1.0], inplace=True)
        self.shadow_actors = [self.plotter.add_mesh(blob.copy(), color="black", opacity=0.22, lighting=False)
                              for _ in range(self.num_agents)]

        # Overlay arrows: one PolyData per kind, refilled each frame; the force arrows in a top layer.
        self._pyvista = pyvista
        self._arrow_geometry = pyvista.Arrow()  # the hidden placeholder of each overlay's mesh
        self._top_layer = self._add_top_layer()
        self.overlay_meshes, self.overlay_actors = {}, {}
        for kind, colour in (("contacts", CONTACT_COLOUR), ("assist", ASSIST_COLOUR), ("target", TARGET_COLOUR)):
            mesh = self._arrow_geometry.copy()  # a placeholder: pyvista refuses empty meshes; hidden
            self.overlay_meshes[kind] = mesh
            self.overlay_actors[kind] = self.plotter.add_mesh(mesh, color=colour, lighting=False)
            self.overlay_actors[kind].visibility = False
            if kind in ("contacts", "assist"):
                self.plotter.renderer.RemoveActor(self.overlay_actors[kind])
                self._top_layer.AddActor(self.overlay_actors[kind])

        font_size = max(8, round(window_size[1] / 44))  # 11 at 480 rows
        self.hud_actor = self.plotter.add_text("", position="upper_left", font_size=font_size, color="#102030")
        self.status_actor = self.plotter.add_text("", position="upper_right", font_size=font_size, color="#a00000")
        for actor in (self.hud_actor, self.status_actor):  # a pale box behind the text keeps it legible
            text_property = actor.GetTextProperty()
            text_property.SetBackgroundColor(1.0, 1.0, 1.0)
            text_property.SetBackgroundOpacity(0.55)
        self.hud_text = ""
        self.key_table_actor = None  # added by show_key_table() in the live viewer

        self._camera_focus = None  # smoothed pelvis position the camera looks at
        row_width = AGENT_SPACING_M * (self.num_agents - 1)
        self._camera_distance = CAMERA_DISTANCE_M + 0.95 * row_width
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

        for agent, actor in enumerate(self.shadow_actors):
            shadow = np.eye(4)
            shadow[:2, 3] = roots[min(agent, len(roots) - 1), :2] + self.agent_offsets[agent, :2]
            shadow[2, 3] = 0.003  # just above the ground, under the arrows
            actor.user_matrix = shadow

        self._set_arrows("contacts", self._smoothed_contacts(contact_points, contact_forces, positions),
                         self.force_lengths)
        self._set_arrows("assist", _per_agent(assist_points, assist_forces, self.num_agents), self.force_lengths)
        if target_velocity is not None:
            velocities = np.asarray(target_velocity, dtype=float).reshape(-1, 3)
            ground_points = roots[: len(velocities)].copy()
            ground_points[:, 2] = 0.02  # just above the ground, under the pelvis
            self._set_arrows("target", [(ground_points[a:a + 1], velocities[a:a + 1])
                                        for a in range(len(velocities))], _metres_per_metre_per_second)
        else:
            self._set_arrows("target", [], _metres_per_metre_per_second)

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

    def _smoothed_contacts(self, contact_points, contact_forces, positions):
        """Per agent (points, forces): each body's resultant contact force, averaged over frames.

        Contacts are impulsive: the solver's force at a frame's last sub-step jumps between 0 and
        several body weights from one frame to the next (the walk: 0 to 3000 N at 33 frames/s), which
        draws a flickering spike. The arrow shows F̄ ← F̄ + α (F − F̄) per frame, α = contact_smoothing
        (F = 0 for a body not touching), at the body's last centre of pressure: at 33 frames/s,
        α = 0.35 averages over about 70 ms, so the weight visibly moves from foot to foot."""
        alpha = self.contact_smoothing
        pairs = _per_agent(contact_points, contact_forces, self.num_agents)
        for agent in range(self.num_agents):
            p, f = pairs[agent] if agent < len(pairs) else (np.zeros((0, 3)), np.zeros((0, 3)))
            bodies, centres, resultants = resultant_per_body(p, f, positions[agent], self.shape_body)
            now = {int(b): (c, r) for b, c, r in zip(bodies, centres, resultants)}
            for key in set(self._contact_average) | {(agent, b) for b in now}:
                if key[0] != agent:
                    continue
                centre, force = now.get(key[1], (None, np.zeros(3)))
                old_centre, old_force = self._contact_average.get(key, (centre, np.zeros(3)))
                average = old_force + alpha * (force - old_force)
                if np.linalg.norm(average) < 0.05 * self.body_weight_n:  # under 2 cm drawn: a speck, gone
                    self._contact_average.pop(key, None)
                else:
                    self._contact_average[key] = (centre if centre is not None else old_centre, average)
        per_agent = []
        for agent in range(self.num_agents):
            mine = [value for key, value in sorted(self._contact_average.items(), key=lambda item: item[0])
                    if key[0] == agent]
            per_agent.append((np.array([c for c, _ in mine]).reshape(-1, 3), np.array([f for _, f in mine]).reshape(-1, 3)))
        return per_agent

    def force_lengths(self, forces):
        """The drawn length (m) of each force (K, 3) in N (``force_arrow_lengths`` with this scene's W)."""
        return force_arrow_lengths(forces, self.body_weight_n)

    def arrow_lengths(self, kind):
        """The lengths (m) of the arrows of one overlay kind as drawn in the last frame, (K,)."""
        return self._drawn_lengths.get(kind, np.zeros(0)).copy()

    def _set_lights(self, pyvista):
        """A warm key light from above the camera's side, a cool fill from the other side, and a dim
        light from below the horizon for the undersides: the shapes' curvature reads, none goes black."""
        self.plotter.remove_all_lights()
        for position, colour, intensity in (((3.0, -4.0, 6.0), "#fff4e0", 0.85),
                                            ((-4.0, 3.0, 3.0), "#dce8ff", 0.35),
                                            ((1.0, -2.0, -3.0), "#ffffff", 0.15)):
            light = pyvista.Light(position=position, focal_point=(0.0, 0.0, 0.0), color=colour,
                                  intensity=intensity, light_type="scene light")
            light.positional = False  # directional: the same wherever the biped has walked to
            self.plotter.add_light(light)

    def _add_top_layer(self):
        """A second, transparent renderer on layer 1 sharing the camera: what it draws is never hidden."""
        from vtkmodules.vtkRenderingCore import vtkRenderer

        top = vtkRenderer()
        top.SetLayer(1)
        top.InteractiveOff()
        top.SetActiveCamera(self.plotter.renderer.GetActiveCamera())
        self.plotter.ren_win.SetNumberOfLayers(2)
        self.plotter.ren_win.AddRenderer(top)
        return top

    def _arrow(self, start, vector, length):
        """One arrow of ``length`` m from ``start`` along ``vector``, as thick as ARROW_SHAFT_RADIUS_M
        whatever its length (a glyph scaled by length makes a short arrow a hair and a long one a
        pillar), its tip at most half of it."""
        tip = min(ARROW_TIP_LENGTH_M, 0.5 * length)
        return self._pyvista.Arrow(start=start, direction=vector, scale=length, tip_length=tip / length,
                                   tip_radius=ARROW_TIP_RADIUS_M / length, shaft_radius=ARROW_SHAFT_RADIUS_M / length,
                                   tip_resolution=12, shaft_resolution=12)

    def _set_arrows(self, kind, pairs, lengths_of):
        """Refill one overlay's arrow mesh from per-agent (points, vectors) pairs; lengths_of(vectors)
        gives each arrow's drawn length (m)."""
        points = [p + self.agent_offsets[a] for a, (p, v) in enumerate(pairs) if len(p)]
        vectors = [v for p, v in pairs if len(p)]
        mesh = self.overlay_meshes[kind]
        if not points:
            self._drawn_lengths[kind] = np.zeros(0)
            self.overlay_actors[kind].visibility = False
            return
        points, vectors = np.concatenate(points), np.concatenate(vectors)
        lengths = lengths_of(vectors)
        keep = lengths > 1e-3  # zero vectors have no direction
        self._drawn_lengths[kind] = lengths[keep]
        if not keep.any():
            self.overlay_actors[kind].visibility = False
            return
        arrows = [self._arrow(point, vector, length)
                  for point, vector, length in zip(points[keep], vectors[keep], lengths[keep])]
        mesh.copy_from(arrows[0].merge(arrows[1:]) if len(arrows) > 1 else arrows[0])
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
