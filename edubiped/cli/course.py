"""`edubiped course`: the instructor's pipeline (edubiped.grading.course): a handout, a Gradescope autograder."""
import click

COURSE_HELP = """The course, ready for a class: what students get, and an autograder for what they hand in.

\b
  edubiped course handout class-handout/        the exercises, chapters and examples (no solutions)
  edubiped course autograder autograder.zip     Gradescope's autograder (setup.sh, run_autograder)
"""


def register(main, bench):
    """Add the ``course`` group to the top-level group ``main``."""

    @main.group("course", help=COURSE_HELP, context_settings={"max_content_width": 100})
    def course_group():
        pass

    @course_group.command("handout")
    @click.argument("out", type=click.Path(file_okay=False))
    @click.option("--source", type=click.Path(file_okay=False, exists=True), default=None,
                  help="The clone to take docs/ and examples/ from (default: here, or the package's).")
    def handout_command(out, source):
        """Write what a student gets into the new folder OUT: docs/examples/ (the exercises), the chapters
        docs/*.md with their images, examples/*.py, and a README. Never tests/solutions."""
        from edubiped.grading.course import CourseError, handout

        try:
            files = handout(out, source)
        except CourseError as error:
            raise click.ClickException(str(error)) from None
        exercises = sum(1 for f in files if f.parts[:2] == ("docs", "examples") and f.suffix == ".py")
        click.echo(f"wrote {len(files)} files to {out} ({exercises} exercises)")

    @course_group.command("autograder")
    @click.argument("zip_path", metavar="OUT.zip", type=click.Path(dir_okay=False))
    @click.option("--exercise", "exercises", multiple=True, help="Grade only this exercise (repeat; default: all).")
    @click.option("--timeout", type=click.FloatRange(0.5, 600.0), default=10.0, show_default=True,
                  help="Seconds each grading test may take.")
    @click.option("--hide", type=click.Choice(["seeded", "none", "all"]), default="seeded", show_default=True,
                  help="Tests shown only after the due date: the random-input ones (seeded), none or all.")
    @click.option("--seed", type=int, default=None, help="One seed for every submission (default: a fresh one each).")
    def autograder_command(zip_path, exercises, timeout, hide, seed):
        """Write Gradescope's autograder zip OUT.zip: setup.sh (PyTorch's CPU build, then this package from
        the source bundled in the zip), run_autograder (grades /autograder/submission, writes
        /autograder/results/results.json), autograder.json (these options)."""
        from edubiped.grading import find
        from edubiped.grading.course import CourseError, autograder

        try:
            chosen = [find(name).id for name in exercises]
        except KeyError as error:
            raise click.UsageError(error.args[0]) from None
        try:
            sizes = autograder(zip_path, chosen or None, timeout=timeout, hide=hide, seed=seed)
        except CourseError as error:
            raise click.ClickException(str(error)) from None
        import os

        click.echo(f"wrote {zip_path}: {len(sizes)} files, {os.path.getsize(zip_path) / 1024:.0f} kB "
                   f"(setup.sh, run_autograder, autograder.json, edubiped/)")

    @course_group.command("run-autograder")
    @click.option("--root", type=click.Path(file_okay=False), default=None,
                  help="The autograder's folder (default: $EDUBIPED_AUTOGRADER_ROOT, else /autograder).")
    @click.option("--config", type=click.Path(dir_okay=False), default=None, help="The zip's autograder.json.")
    def run_command(root, config):
        """What the zip's run_autograder runs: grade ROOT/submission, write ROOT/results/results.json."""
        from edubiped.grading.course import run_autograder

        run_autograder(root, config)
