"""The runnable scripts in examples/ run (short versions)."""
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("script, args", [("drop_biped.py", ["--seconds", "0.5"]),
                                          ("walk_with_the_shipped_policy.py", ["--seconds", "3"])])
def test_example_runs(script, args):
    result = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip()
