"""Time the SVM protocol (grid of 50 fits + refit + predict) with the kernel matrix
precomputed against libsvm forming each kernel value, and check they agree.

    python -m src.bench --svm                       # n = 1000 and 4000 fit, L = 320 and 9996
    python -m src.bench --svm --sizes 2000 --dims 9996 --kernels precomputed

Data: Gaussian blobs (9 classes, overlapping) of the given sizes; one BLAS thread, as the
scoring runs. Prints seconds per kernel, the chosen C and whether the test predictions agree.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
from threadpoolctl import threadpool_limits

from src.evaluation.classify import KERNELS, fit_svm
from src.machine.hardware import cpu_model


def blobs(n: int, dim: int, seed: int, classes: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """(n, dim) features, (n,) labels: unit-std blobs whose centres are 0.05 * sqrt(dim) apart
    on average, so that the classes overlap and the grid's C matters."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, classes, n)
    centres = np.random.default_rng(0).normal(scale=0.06, size=(classes, dim))
    return centres[y] + rng.normal(size=(n, dim)), y


def bench(n: int, dim: int, kernels: list[str]) -> list[dict]:
    """One row per kernel: {n, dim, kernel, seconds, C, acc}; also `agree` (predictions equal
    to the first kernel's)."""
    z, y = blobs(n, dim, seed=1)
    zt, yt = blobs(max(n // 4, 10), dim, seed=2)
    rows, first = [], None
    for kernel in kernels:
        start = time.perf_counter()
        with threadpool_limits(limits=1):
            svm, info = fit_svm(z, y, n_jobs=1, kernel=kernel)
            predicted = svm.predict(zt)
        seconds = time.perf_counter() - start
        first = predicted if first is None else first
        rows.append({"n": n, "dim": dim, "kernel": kernel, "seconds": round(seconds, 2),
                     "C": info["C"], "acc": round(float((predicted == yt).mean()), 4),
                     "agree": bool(np.array_equal(predicted, first))})
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="1000,4000", help="fit-set sizes (comma-separated)")
    p.add_argument("--dims", default="320,9996", help="feature counts (comma-separated)")
    p.add_argument("--kernels", default=",".join(KERNELS))
    args = p.parse_args(argv)
    print(f"CPU: {cpu_model()} ({platform.machine()}), 1 BLAS thread, 1 job")
    print("| fit n | features | kernel | seconds | C | test acc | same predictions |")
    print("|---|---|---|---|---|---|---|")
    for dim in (int(d) for d in args.dims.split(",")):
        for n in (int(s) for s in args.sizes.split(",")):
            for r in bench(n, dim, args.kernels.split(",")):
                print(f"| {r['n']} | {r['dim']} | {r['kernel']} | {r['seconds']} | {r['C']:g} "
                      f"| {r['acc']} | {'yes' if r['agree'] else 'NO'} |", flush=True)
