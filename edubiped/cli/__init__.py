"""The `edubiped` command line: a click group, one module per command group.

``model`` (``edubiped model``), ``train`` (``train``, ``evaluate``, ``export-policy``, ``plot``),
``experiment`` (``experiment``), ``play`` (``play``), ``bench`` (``bench physics|env|train|render``). The work is done outside this
package; these modules turn options into calls and errors into one line.

Each command module exposes ``register(main, bench)`` and adds its commands to the top-level group
``main`` or to the ``bench`` group, so that no single file has to know every command.
"""
import click

from edubiped import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="edubiped")
def main():
    """edubiped: teach a 3D biped to stand and walk, on physics you can read."""


@main.group("bench")
def bench_group():
    """Benchmarks: speed of the physics, the environment, training and rendering."""


def _register_all():
    # Imported here, not at the top, so `edubiped --help` stays fast and one broken command
    # module cannot hide the others' help.
    from edubiped.cli import bench, course, experiment, grade, model, play, sweep, train

    for module in (model, train, experiment, sweep, play, grade, course, bench):
        module.register(main, bench_group)


_register_all()
