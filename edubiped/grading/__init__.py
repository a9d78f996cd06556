"""The course's graders: ``edubiped grade`` scores a student's exercise files (docs/examples/).

| module | what |
|---|---|
| ``exercises`` | ``EXERCISES``: the one table of exercises (id, file, chapter section, what may not be called) |
| ``check`` | comparing with a tolerance, ``GradeFailure``; loading a student's file and the forbidden-call watch (the sandbox's) |
| ``models`` | the small models and random inputs the graders share |
| ``plugin`` | the pytest plugin the graders run under: fixtures, points, one signed JSON line per result |
| ``graders/grade_<stem>.py`` | one pytest module per exercise, each test worth ``@pytest.mark.points(n)`` |
| ``runner`` | ``grade()``: pytest in a watched child process; the score table; Gradescope's results.json |
| ``sandbox`` | the process that runs the student's code (unprivileged under root) and answers in data |
| ``remote`` | the grader's side of it: ``student.aba(...)`` as a request, objects kept there by handle |
| ``wire`` | the plain data (JSON, arrays as bytes, never a pickle) between the two |
| ``course`` | ``edubiped course``: the handout, Gradescope's autograder zip and its run |

docs/examples/README.md explains the course's side: how to fill in and grade an exercise.
"""
from edubiped.grading.exercises import EXERCISES, find
from edubiped.grading.runner import GradingError, grade, gradescope, score_table

__all__ = ["EXERCISES", "GradingError", "find", "grade", "gradescope", "score_table"]
