"""The runnable scripts in examples/ run (short versions)."""
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("script, args, expect", [
    ("drop_biped.py", ["--seconds", "0.5"], None),
    ("walk_with_the_shipped_policy.py", ["--seconds", "3"], None),
    ("assisted_and_alone.py", ["--seconds", "1", "--agents", "2"], ["helped at scale 0.6: up", "alone: up"]),
    ("walk_backwards.py", ["--seconds", "0.5"], ["-> skill 'walk_backwards'", "trains 3 policies"]),
])
def test_example_runs(script, args, expect):
    result = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip()
    for words in expect or ():
        assert words in result.stdout, result.stdout
