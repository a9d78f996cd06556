"""The `edubiped` command line: a click group whose commands live beside the code they drive.

Each command module exposes ``register(main, bench)`` and adds its commands to the top-level group
``main`` or to the ``bench`` group, so that no single file has to know every command.
"""
import click

from edubiped import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="edubiped")
def main():
    """edubiped: teach a 3D biped to stand and walk, on physics you can read."""


@main.group()
def bench():
    """Benchmarks: speed of the physics, the environment, training and rendering."""


def _register_all():
    # Imported here, not at the top, so `edubiped --help` stays fast and one broken command
    # module cannot hide the others' help.
    from edubiped import cli_bench, cli_model, cli_play, cli_train

    for module in (cli_model, cli_bench, cli_train, cli_play):
        module.register(main, bench)


_register_all()

if __name__ == "__main__":
    main()
