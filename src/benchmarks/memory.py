"""Memory benchmark of long series: `python -m src.bench --memory [--lengths 1e3,1e4,1e5,1e6]`.

Per length T, in a fresh process (so that its peak RSS is this length's): an npz of six train
series (one of T steps, five of 1,000; 6 channels, random walks) and six test series of 500
steps, set up by the real DataModule (dataset=npz, TS-Rep defaults: the paper's encoder,
batch 16 -> 6, online bank), `--steps` training steps of a Lightning Trainer (which runs the
src.systems.memory_budget check first), then the train and test sets encoded (src.models.represent). Prints
the peak RSS (VmHWM) after setup, after training and after encoding, the step time, and
src.systems.memory_budget's estimate of the worst step, as a markdown table (docs/performance.md,
"Memory on long series").
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from src.benchmarks.scale import vm_hwm_mb

SHORT, TEST_STEPS, CHANNELS = 1000, 500, 6


def write_data(root: Path, length: int) -> tuple[Path, Path]:
    """train.npz (6 series: one of `length` steps, five of SHORT; NaN-padded) and test.npz."""
    rng = np.random.default_rng(0)
    t = max(length, SHORT)
    data = np.full((6, t, CHANNELS), np.nan, dtype=np.float32)
    data[1:, :SHORT] = rng.normal(size=(5, SHORT, CHANNELS)).cumsum(1)
    data[0, :length] = rng.normal(size=(length, CHANNELS)).cumsum(0)
    labels = np.array(list("aabbcc"))
    train, test = root / "train.npz", root / "test.npz"
    np.savez(train, data=data, labels=labels)
    np.savez(test, data=rng.normal(size=(6, TEST_STEPS, CHANNELS)), labels=labels)
    return train, test


def measure(length: int, steps: int, overrides: list[str]) -> dict[str, Any]:
    """One length in this process: setup, training steps, encoding; peak RSS after each."""
    import lightning as L
    import torch
    from hydra import compose, initialize_config_dir

    from src.models.represent import encode_set
    from src.run.build import build_datamodule, build_system, quiet_lightning
    from src.systems.memory_budget import estimate_training

    torch.set_num_threads(1)
    quiet_lightning()
    with tempfile.TemporaryDirectory() as tmp:
        train, test = write_data(Path(tmp), length)
        from src.io.paths import CONF as conf
        with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
            cfg = compose("config", overrides=["dataset=npz", f"dataset.path={train}",
                                               f"dataset.test_path={test}", "threads=1",
                                               *overrides])
        dm = build_datamodule(cfg)
        system = build_system(cfg, dm)
        setup_mb = vm_hwm_mb()
        est = estimate_training(dm.train_set, dm.batch_size, dm.view_sampler, system.encoder,
                                int(getattr(system, "length_buckets", 1)))
        trainer = L.Trainer(max_steps=steps, logger=False, enable_checkpointing=False,
                            enable_progress_bar=False, enable_model_summary=False,
                            accelerator="cpu", num_sanity_val_steps=0)
        start = time.perf_counter()
        trainer.fit(system, datamodule=dm)
        step_s = (time.perf_counter() - start) / steps
        train_mb = vm_hwm_mb()
        start = time.perf_counter()
        for part in (dm.train_set, dm.test_set):
            encode_set(system.encoder, part, dm.eval_batch_size)
        encode_s = time.perf_counter() - start
    return {"length": length, "setup_mb": round(setup_mb), "train_mb": round(train_mb),
            "encode_mb": round(vm_hwm_mb()), "step_s": round(step_s, 2),
            "encode_s": round(encode_s, 2), "estimate_mb": round(est.total / 2**20)}


def table(rows: list[dict[str, Any]]) -> str:
    head = ("| series length | peak RSS after setup | after training | after encoding | "
            "estimate of the worst step (extra) | s / step | encode s |\n"
            "|---:|---:|---:|---:|---:|---:|---:|\n")
    return head + "".join(
        f"| {r['length']:,} | {r['setup_mb']:,} MiB | {r['train_mb']:,} MiB | "
        f"{r['encode_mb']:,} MiB | {r['estimate_mb']:,} MiB | {r['step_s']} | "
        f"{r['encode_s']} |\n" for r in rows)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--lengths", default="1e3,1e4,1e5,1e6")
    p.add_argument("--steps", type=int, default=2)
    p.add_argument("--one", type=float, help=argparse.SUPPRESS)  # the child process
    p.add_argument("overrides", nargs="*", help="config overrides of every run")
    args = p.parse_args(argv)
    if args.one is not None:
        print(json.dumps(measure(int(args.one), args.steps, args.overrides)))
        return
    rows = []
    for length in (int(float(x)) for x in args.lengths.split(",")):
        res = subprocess.run([sys.executable, "-m", "src.bench", "--memory", "--one", str(length),
                              "--steps", str(args.steps), *args.overrides],
                             capture_output=True, text=True)
        if res.returncode != 0:
            tail = (res.stderr.strip().splitlines() or ["?"])[-1]
            print(f"length {length:,}: exit {res.returncode}: {tail}", flush=True)
            continue
        rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), flush=True)
    print(table(rows))
