"""Start-up cost of a run's process, before / after issue 20, side by side in one run (printed, never asserted).

- LQR gains in a fresh process: `import control; control.lqr(...)` (before: every run process paid it)
  against `orient.control.lqr_gains` (after: SciPy's Riccati solver, the same bits).
- The polar body CNN per run: `load_model` every run (before) against once per worker (after).

    .venv/bin/python benchmarks/bench_startup.py [--repeats 5]

Figures are medians with min–max over fresh processes; machines of this kind differ by ~2×
and a shared machine more, so read the ratio beside the times.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

BEFORE = ("import time; t = time.perf_counter(); import numpy as np, control; "
          "control.lqr(np.array([[0., 1.], [0., -30.]]), np.array([[0.], [30.]]), 200 * np.eye(2), np.array([[1.]])); "
          "print(time.perf_counter() - t)")
AFTER = ("import time; t = time.perf_counter(); from orient.control import make_controller; make_controller('lqr'); "
         "print(time.perf_counter() - t)")
MODEL = ("import time; from orient.vision.detector import load_model; load_model(None); t = time.perf_counter(); "
         "[load_model(None) for _ in range(10)]; print((time.perf_counter() - t) / 10)")


def fresh(code: str, repeats: int) -> list[float]:
    """Seconds the code reports, each in a fresh interpreter."""
    return [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
            for _ in range(repeats)]


def spread(values: list[float]) -> str:
    return f"{statistics.median(values):.3f} s (min {min(values):.3f}, max {max(values):.3f}, n = {len(values)})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    started = time.perf_counter()
    before, after = [], []
    for _ in range(args.repeats):  # interleaved, so the machine's load falls on both alike
        before += fresh(BEFORE, 1)
        after += fresh(AFTER, 1)
    print(f"LQR gains in a fresh process, import included: before (python-control) {spread(before)}")
    print(f"                                              after (lqr_gains, SciPy)  {spread(after)}")
    print(f"  ratio before / after (medians): {statistics.median(before) / statistics.median(after):.1f}×")
    per_run = fresh(MODEL, 1)
    print(f"CNN load per run (before; after: once per worker): {spread(per_run)}")
    print(f"({time.perf_counter() - started:.0f} s in all)")


if __name__ == "__main__":
    main()
