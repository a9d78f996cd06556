"""Can this machine draw off screen? Find out before VTK is asked to, because VTK segfaults without GL.

VTK picks its OpenGL window class at run time; ``VTK_DEFAULT_OPENGL_WINDOW`` names the one to use:

- ``vtkEGLRenderWindow``: Mesa's EGL with the software rasteriser, no X server needed
  (Debian: ``libegl1 libgl1-mesa-dri``).
- ``vtkOSOpenGLRenderWindow``: OSMesa, also no X server (Debian: ``libosmesa6``).
- ``vtkXOpenGLRenderWindow``: a real X display (what a live window needs).

A missing library makes VTK crash the whole process, so we (1) look for the shared libraries with
``ctypes.util.find_library`` and (2) render one tiny frame in a *subprocess*. Only when that child
succeeds do we let this process create a render window. The answer is cached for the process.
"""
import ctypes.util
import os
import subprocess
import sys

INSTALL_HINT = "apt-get install libegl1 libgl1-mesa-dri (or libosmesa6)"

_WINDOW_FOR_LIBRARY = {"EGL": "vtkEGLRenderWindow", "OSMesa": "vtkOSOpenGLRenderWindow"}

# The child renders a 32x32 frame and prints its mean brightness; a crash shows up as a signal exit.
_PROBE_SCRIPT = """
import pyvista
plotter = pyvista.Plotter(off_screen=True, window_size=(32, 32))
plotter.add_mesh(pyvista.Sphere())
image = plotter.screenshot(return_img=True)
plotter.close()
print("probe-ok", image.shape[0], image.shape[1])
"""

_checked_backend = None


class RenderUnavailable(RuntimeError):
    """Rendering cannot work here; the message is one line saying what to install or change."""

    def __init__(self, message):
        super().__init__(" ".join(str(message).split()))  # always exactly one line


def require_pyvista():
    """Import pyvista (the ``render`` extra) or explain in one line how to install it."""
    try:
        import pyvista
    except ImportError as error:
        raise RenderUnavailable(
            f"pyvista is not installed ({error}); install the render extra: pip install 'edubiped[render]'"
        ) from None
    return pyvista


def has_display():
    """True when an X (or Wayland) display is available for a live window."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _offscreen_window_candidates():
    """Off-screen VTK window classes whose GL library is installed, best first."""
    return [window for library, window in _WINDOW_FOR_LIBRARY.items() if ctypes.util.find_library(library)]


def _probe_in_subprocess(window_class, timeout_s=60.0):
    """Render one tiny frame in a child process with this window class; return (ok, reason)."""
    env = dict(os.environ)
    if window_class:
        env["VTK_DEFAULT_OPENGL_WINDOW"] = window_class
    try:
        child = subprocess.run(
            [sys.executable, "-c", _PROBE_SCRIPT], env=env, capture_output=True, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        return False, f"the probe took longer than {timeout_s:.0f} s"
    if child.returncode == 0 and "probe-ok" in child.stdout:
        return True, ""
    if child.returncode < 0:
        return False, f"VTK crashed with signal {-child.returncode}"
    last_line = (child.stderr.strip().splitlines() or ["no output"])[-1]
    return False, f"exit status {child.returncode}: {last_line[:160]}"


def ensure_offscreen_rendering():
    """Make sure off-screen rendering works in this process, choosing the VTK window class if needed.

    Returns the window class in use (or ``"default"`` when VTK's own choice was probed and works).
    Raises :class:`RenderUnavailable` with one line naming the Debian packages to install.
    Set ``EDUBIPED_SKIP_GL_PROBE=1`` to trust the environment and skip the subprocess.
    """
    global _checked_backend
    if _checked_backend is not None:
        return _checked_backend
    require_pyvista()

    chosen = os.environ.get("VTK_DEFAULT_OPENGL_WINDOW")
    if chosen:
        candidates = [chosen]  # the user chose; respect it and only check that it works
    elif has_display():
        candidates = [None] + _offscreen_window_candidates()  # VTK's default (X) first
    else:
        candidates = _offscreen_window_candidates()
        if not candidates:
            raise RenderUnavailable(
                f"no display and no off-screen OpenGL library (libEGL or libOSMesa) found; "
                f"for headless rendering run: {INSTALL_HINT}"
            )

    if os.environ.get("EDUBIPED_SKIP_GL_PROBE") == "1":
        working = candidates[0]
    else:
        failures = []
        working = "none"
        for window_class in candidates:
            ok, reason = _probe_in_subprocess(window_class)
            if ok:
                working = window_class
                break
            failures.append(f"{window_class or 'default window'}: {reason}")
        if working == "none":
            raise RenderUnavailable(
                f"off-screen OpenGL does not work here ({'; '.join(failures)}); "
                f"for headless rendering run: {INSTALL_HINT}"
            )

    if working:
        os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = working  # VTK reads it when a window is created
    _checked_backend = working or "default"
    return _checked_backend


def offscreen_unavailable_reason():
    """The one-line reason off-screen rendering cannot work here, or None if it can (for test skips)."""
    try:
        ensure_offscreen_rendering()
    except RenderUnavailable as error:
        return str(error)
    return None
