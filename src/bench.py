"""Benchmarks: `python -m src.bench [--quick] [--shapes ...]` times our training step beside the
reference formulation (src/benchmarks/step.py); one flag picks another benchmark instead:

    --scale    the out-of-core path on packed stores of 10^4..10^6 series  (src/benchmarks/scale.py)
    --busy     the training loop at 1 and 2 threads with one core busy     (src/benchmarks/busy.py)
    --memory   peak RSS when training on long series                       (src/benchmarks/memory.py)
    --ab       interleaved A/B timing of one setting of the step           (src/benchmarks/ab.py)
    --svm      the SVM grid, precomputed kernel against libsvm's           (src/benchmarks/svm.py)
    --stream   the streaming encoder against re-encoding a window per sample (src/benchmarks/stream.py)
    --recordings  reading a multi-sensor archive into windows; BorealTC's loader (src/benchmarks/recordings.py)

`python -m src.bench <flag> --help` gives that benchmark's options. Every figure names the CPU.
"""

from __future__ import annotations

import importlib
import sys

BENCHMARKS = {"--scale": "scale", "--busy": "busy", "--memory": "memory", "--ab": "ab",
              "--svm": "svm", "--stream": "stream",
              "--recordings": "recordings"}


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("-h", "--help"):
        print(__doc__.strip())
    chosen = [a for a in argv if a in BENCHMARKS]
    if len(chosen) > 1:
        raise SystemExit(f"error: choose one benchmark; got {' '.join(chosen)}")
    name = BENCHMARKS[chosen[0]] if chosen else "step"
    module = importlib.import_module(f"src.benchmarks.{name}")
    module.main([a for a in argv if a not in BENCHMARKS] if name != "step" else argv)


if __name__ == "__main__":
    main()
