"""One pytest module per exercise (``grade_<stem>.py``), run by ``edubiped.grading.runner``."""
