"""`edubiped grade`: score a student's exercise files with the course's graders (edubiped.grading)."""
import json
import random
from pathlib import Path

import click

GRADE_HELP = """Grade the course's exercises: a score table per exercise and in total.

EXERCISE is an id (2.4), a file name (ex2_4_aba.py) or its last part (aba); without one, every
exercise is graded. The student's files are read from --path (default: docs/examples/ of this clone,
the untouched exercises). --json writes Gradescope's results.json (`edubiped course autograder`
writes a whole Gradescope autograder). The student's code runs in a sandbox process of its own.

\b
  edubiped grade                              every exercise in docs/examples/
  edubiped grade 2.4 aba --path my_answers/   two exercises of a student's folder
  edubiped grade --path /autograder/submission --json /autograder/results/results.json
"""


def default_folder():
    """docs/examples/ under the working directory, else next to the package in a clone; None if neither."""
    import edubiped

    for candidate in (Path.cwd() / "docs" / "examples", Path(edubiped.__file__).resolve().parents[1] / "docs" / "examples"):
        if candidate.is_dir():
            return candidate
    return None


def register(main, bench):
    """Add ``grade`` to the top-level group ``main``."""

    @main.command("grade", help=GRADE_HELP, context_settings={"max_content_width": 100})
    @click.argument("exercises", nargs=-1)
    @click.option("--path", "folder", type=click.Path(file_okay=False), default=None,
                  help="The folder of the student's exercise files (default: docs/examples/).")
    @click.option("--json", "json_path", type=click.Path(dir_okay=False), default=None,
                  help="Also write Gradescope's results.json here.")
    @click.option("--timeout", type=click.FloatRange(0.5, 600.0), default=10.0, show_default=True,
                  help="Seconds the student's code may take in each grading test.")
    @click.option("--seed", type=int, default=None,
                  help="Seed of the random inputs (default: fresh ones; the header says which, to repeat them).")
    @click.option("--plot", is_flag=True, default=False,
                  help="Where a test of 2.4, 2.5 or 2.6 fails, draw your result against the reference "
                       "(grading-plots/<exercise>.png here); the feedback names the file.")
    def grade_command(exercises, folder, json_path, timeout, seed, plot):
        from edubiped.files import atomic_write_text
        from edubiped.grading import EXERCISES, GradingError, find, grade, gradescope, score_table
        from edubiped.grading.runner import feedback_text

        try:
            chosen = [find(name) for name in exercises] if exercises else list(EXERCISES)
        except KeyError as error:
            raise click.UsageError(error.args[0]) from None
        chosen = list(dict.fromkeys(chosen))
        if folder is None:
            folder = default_folder()
            if folder is None:
                raise click.UsageError("no docs/examples/ here or next to the package: give the student's "
                                       "folder with --path DIR")
        folder = Path(folder)
        if not folder.is_dir():
            raise click.UsageError(f"--path {folder}: no such folder; give the folder of the exercise files")
        seed = random.randrange(10**6) if seed is None else seed
        click.echo(f"grading {len(chosen)} exercise(s) in {folder} (inputs of seed {seed}: --seed {seed} repeats them)")
        try:
            results = grade(chosen, folder, timeout=timeout, seed=seed,
                            plot_dir=Path.cwd() / "grading-plots" if plot else None)
        except GradingError as error:
            raise click.ClickException(str(error)) from None
        feedback = feedback_text(results)
        if feedback:
            click.echo("\n" + feedback)
        click.echo("\n" + score_table(results))
        if json_path:
            from edubiped.files import WriteError

            try:
                atomic_write_text(json_path, json.dumps(gradescope(results), indent=1, ensure_ascii=False) + "\n")
            except WriteError as error:
                raise click.ClickException(str(error)) from None
            click.echo(f"wrote {json_path} (Gradescope results.json)")
