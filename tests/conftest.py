"""The suite compiles numba's kernels in the foreground: a first single-agent env would otherwise
run as Python while a background process compiles it (edubiped/envs/warmup.py), which its own
tests in test_compile_cache.py exercise on purpose."""
import os

os.environ.setdefault("EDUBIPED_COMPILE", "foreground")
