"""Rendering with pyvista (the ``render`` extra): a scene of collision shapes, recording, a live player.

Nothing here imports pyvista at module import time, so ``edubiped --help`` stays fast and a missing
pyvista is reported as one line (:class:`RenderUnavailable`) when rendering is actually asked for.
"""
from edubiped.render.headless import RenderUnavailable, ensure_offscreen_rendering, offscreen_unavailable_reason
from edubiped.render.recorder import Recorder
from edubiped.render.scene import BOX, CAPSULE, SPHERE, SceneRenderer

__all__ = [
    "BOX", "CAPSULE", "SPHERE", "Recorder", "RenderUnavailable", "SceneRenderer",
    "ensure_offscreen_rendering", "offscreen_unavailable_reason",
]
