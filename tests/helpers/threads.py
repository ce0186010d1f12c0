"""Run a Python snippet in a fresh interpreter with a given BLAS/OpenMP thread count: the only way to
change those counts for numpy once it is loaded."""

import os
import subprocess
import sys


def output_with_threads(script: str, threads: int, timeout: float = 300) -> str:
    """`script`'s standard output (stripped), run with OMP/OpenBLAS/MKL limited to `threads`."""
    count = str(threads)
    env = {
        **os.environ,
        "OMP_NUM_THREADS": count,
        "OPENBLAS_NUM_THREADS": count,
        "MKL_NUM_THREADS": count,
        "PYTHONHASHSEED": "0",
    }
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=timeout
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()
