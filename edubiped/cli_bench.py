"""Commands registered on the `edubiped` click group (see edubiped/cli.py)."""


def register(main, bench):
    """Add this module's commands to the top-level group ``main`` and the ``bench`` group."""
