"""Experiments: many trainings compared (``experiment.py``: arms x seeds, evaluated unassisted as
they go; ``multiskill_experiment.py``: stand and walk, two policies against one; ``sweep.py``: a
grid of config values), run here, side by side or on Ray by ``edubiped.cluster``."""
