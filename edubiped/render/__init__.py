"""Rendering with pyvista (the ``render`` extra): a scene of collision shapes, recording, a live player.

Nothing here imports pyvista at module import time, so ``edubiped --help`` stays fast and a missing
pyvista is reported as one line (:class:`RenderUnavailable`) when rendering is actually asked for.
"""
from edubiped.render.headless import RenderUnavailable, ensure_offscreen_rendering, offscreen_unavailable_reason
from edubiped.render.player import EnvRenderer, KEY_TABLE, PlayerControls, CommandSchedule, key_table_text, play
from edubiped.render.recorder import Recorder
from edubiped.render.scene import BOX, CAPSULE, SPHERE, SceneRenderer

__all__ = [
    "BOX", "CAPSULE", "SPHERE", "EnvRenderer", "KEY_TABLE", "PlayerControls", "Recorder", "RenderUnavailable", "SceneRenderer",
    "CommandSchedule",
    "ensure_offscreen_rendering", "key_table_text",
    "offscreen_unavailable_reason", "play",
]
