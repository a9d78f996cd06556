"""Optional extras in tests: skip when an extra is not installed at all, fail when it is installed
but broken (``pytest.importorskip`` would skip both, hiding a broken install)."""
import importlib
import importlib.util

import pytest


def require(module, extra="render"):
    """Import ``module``; skip the test only if it is not installed (``pip install -e ".[EXTRA]"``)."""
    if importlib.util.find_spec(module.split(".")[0]) is None:
        pytest.skip(f"{module} is not installed (the {extra} extra: pip install -e \".[{extra}]\")")
    return importlib.import_module(module)


def require_offscreen_rendering():
    """pyvista installed (else skip) and an off-screen OpenGL context available (else skip, saying why)."""
    require("pyvista")
    from edubiped.render import headless

    reason = headless.offscreen_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
