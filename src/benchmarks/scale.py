"""Scale benchmark of the out-of-core path: `python -m src.bench --scale [--sizes 1e4,1e5,1e6]`.

Per size N: a synthetic packed store of N train series (100 steps x 6 channels, float32,
4 classes; plus min(N // 10, 10^4) test series) written by src.data.pack's write_store, then,
in a fresh process (so that its peak RSS is this size's): the time to draw a batch (read,
standardise, cut the views: 100 batches, no model), a short TS-Rep training run on
`dataset=packed` with the paper's encoder (the real DataModule, view sampler, online bank
and Lightning loop; median step time after a warm-up), the peak RSS of that run (VmHWM),
train-set encoding series/s (src.models.represent.encode_set over a random sample of the store,
read lazily), the epoch-bank refresh time (the whole train set encoded and written into the
NN bank: measured at N <= --full-refresh, else N / the encoding rate + the measured table
write), and the exact L1 search of one batch of queries in an N-row bank (faiss, as
training does). At the smallest size the same run on the in-memory path (the store read
into a SeriesSet) gives the steps/s and RSS to compare with; the two are alternated
--repeats times and the fastest run of each kept (the least disturbed on a shared machine).

Sizes whose store does not fit on the disk (shutil.disk_usage, with 1 GiB to spare) are
skipped, with a line saying so. Prints a table and writes the rows as JSON (--json).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

STEPS, CHANNELS, CLASSES = 100, 6, 4
SPARE = 1 << 30  # bytes of disk left free


def vm_hwm_mb() -> float:
    """Peak resident set size of this process so far, MiB (/proc/self/status VmHWM)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def store_bytes(n_train: int) -> int:
    """Disk bytes of a synthetic store of n_train train series (values, offsets, labels)."""
    n = n_train + n_test(n_train)
    return n * (STEPS * CHANNELS * 4 + 16)


def n_test(n_train: int) -> int:
    return max(2, min(n_train // 10, 10_000))


def write_synthetic(path: Path, n: int, seed: int = 0, block: int = 10_000) -> float:
    """A synthetic packed store at `path` (train n series, test n_test(n)); returns seconds.

    Series of class k: N(0, 1) noise plus a sine of period 10 (k + 1) steps in channel k % 6,
    written in blocks of `block` series (bounded memory)."""
    from src.data.store_writer import SplitSource, write_store

    t = np.arange(STEPS)
    waves = np.stack([np.sin(2 * np.pi * t / (10 * (k + 1))) for k in range(CLASSES)])

    def split(count: int, offset: int) -> SplitSource:
        labels = np.random.default_rng([seed, offset]).integers(0, CLASSES, count)

        def blocks():
            for lo in range(0, count, block):
                hi = min(lo + block, count)
                rng = np.random.default_rng([seed, offset, lo])
                x = rng.standard_normal((hi - lo, STEPS, CHANNELS), dtype=np.float32)
                lab = labels[lo:hi]
                x[np.arange(hi - lo), :, lab % CHANNELS] += waves[lab].astype(np.float32)
                yield x.reshape(-1, CHANNELS)

        return SplitSource(np.full(count, STEPS, dtype=np.int64), blocks, labels,
                           [f"class{k}" for k in range(CLASSES)], None,
                           f"synthetic {count} x {STEPS} x {CHANNELS}")

    start = time.perf_counter()
    write_store(path, {"train": split(n, 0), "test": split(n_test(n), 1)}, CHANNELS,
                dataset={"name": "synthetic", "n": n, "seed": seed}, overwrite=True,
                progress=False)
    return time.perf_counter() - start


def _cfg(store: Path, steps: int, batch: int, threads: int):
    from hydra import compose, initialize_config_dir

    from src.io.paths import CONF

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=[
            "dataset=packed", f"dataset.path={store}", f"dataset.batch_size={batch}",
            f"trainer.max_steps={steps}", f"threads={threads}", "paths.output_dir=unused",
            "callbacks.clusterability=null", f"model.bank.warmup_steps={steps + 1}"])


def in_memory_loader(store: Path):
    """The store's splits read into SeriesSets (the in-memory path on the same data)."""
    from src.data.packed import load_packed
    from src.data.series import SeriesSet, Splits

    packed = load_packed(store)

    def one(s):
        return SeriesSet(list(s.series), s.labels, s.class_names, s.source)

    return lambda: Splits(one(packed.train), one(packed.test))


def run_one(store: Path, mode: str, steps: int, warmup: int, batch: int, threads: int,
            sample: int, full_refresh: int) -> dict[str, Any]:
    """The measurements of one size in this process (see the module docstring)."""
    import warnings

    import lightning as L
    import torch

    from src.models.represent import encode_set
    from src.run.build import build_datamodule, build_system, quiet_lightning, seed_run

    quiet_lightning()
    warnings.filterwarnings("ignore", message=".*nearest-neighbour positive starts.*")
    cfg = _cfg(store, steps, batch, threads)
    seed_run(cfg)
    rss_start = vm_hwm_mb()
    t0 = time.perf_counter()
    dm = build_datamodule(cfg, loader=in_memory_loader(store) if mode == "memory" else None)
    setup_s = time.perf_counter() - t0
    loader = iter(dm.train_dataloader())  # the data path alone: read, standardise, views
    next(loader)
    t0 = time.perf_counter()
    for _ in range(100):
        next(loader)
    loader_ms = (time.perf_counter() - t0) * 10
    del loader
    system = build_system(cfg, dm)
    n = len(dm.train_set)

    class Clock(L.Callback):
        def __init__(self):
            self.marks: list[float] = []

        def on_train_batch_end(self, *args, **kwargs):
            self.marks.append(time.perf_counter())

    clock = Clock()
    trainer = L.Trainer(max_steps=steps, max_epochs=-1, logger=False, accelerator="cpu",
                        precision="32-true", enable_progress_bar=False,
                        enable_checkpointing=False, enable_model_summary=False,
                        callbacks=[clock], num_sanity_val_steps=0, limit_val_batches=0)
    trainer.fit(system, datamodule=dm)
    step_s = statistics.median(np.diff(clock.marks[warmup:]))
    out: dict[str, Any] = {
        "n_train": n, "mode": mode, "batch_size": batch, "steps": steps, "threads": threads,
        "setup_s": round(setup_s, 3), "loader_ms_per_batch": round(loader_ms, 2),
        "s_per_step": round(step_s, 4),
        "steps_per_s": round(1 / step_s, 3), "rss_after_imports_mb": round(rss_start, 1),
        "peak_rss_train_mb": round(vm_hwm_mb(), 1)}
    if mode == "memory":
        return out

    encoder = system.encoder
    rng = np.random.default_rng(0)
    rows = np.sort(rng.choice(n, min(n, sample), replace=False))
    view = dm.train_set.take(rows)
    encode_set(encoder, dm.train_set.take(rows[:256]), 256)  # warm-up
    t0 = time.perf_counter()
    encode_set(encoder, view, 256)
    rate = len(rows) / (time.perf_counter() - t0)
    out["encode_series_per_s"] = round(rate, 1)

    bank = system.bank
    if n <= full_refresh:  # what BankRefresh does at a refresh: encode all, replace the table
        t0 = time.perf_counter()
        z = torch.from_numpy(encode_set(encoder, dm.train_set, dm.eval_batch_size))
        bank.replace_all(z)
        out["bank_refresh_s"] = round(time.perf_counter() - t0, 2)
        out["bank_refresh_measured"] = True
    else:
        z = torch.randn(n, bank.values.shape[1])
        t0 = time.perf_counter()
        bank.replace_all(z)
        write = time.perf_counter() - t0
        out["bank_refresh_s"] = round(n / rate + write, 1)
        out["bank_refresh_measured"] = False
    del z
    queries = torch.randn(batch, bank.values.shape[1])
    exclude = torch.arange(batch)
    bank.nearest(queries, exclude)  # warm-up
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        bank.nearest(queries, exclude)
        times.append(time.perf_counter() - t0)
    out["bank_search_s"] = round(statistics.median(times), 4)
    out["peak_rss_mb"] = round(vm_hwm_mb(), 1)
    return out


def parse_sizes(text: str) -> list[int]:
    """'1e4,1e5' or '10000,100000' -> [10000, 100000]."""
    try:
        sizes = [int(float(s)) for s in text.split(",") if s.strip()]
    except ValueError:
        raise SystemExit(f"--sizes {text!r}: comma-separated numbers of series, e.g. 1e4,1e5"
                         ) from None
    if not sizes or min(sizes) < 2:
        raise SystemExit(f"--sizes {text!r}: each size must be at least 2 series")
    return sizes


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table."""
    cols = [("n_train", "N"), ("mode", "path"), ("store_gb", "store GB"),
            ("write_s", "write s"), ("loader_ms_per_batch", "batch read ms"),
            ("steps_per_s", "steps/s"),
            ("peak_rss_train_mb", "train peak RSS MiB"),
            ("encode_series_per_s", "encode series/s"), ("bank_refresh_s", "bank refresh s"),
            ("bank_search_s", "bank search s"), ("peak_rss_mb", "peak RSS MiB")]
    lines = ["| " + " | ".join(h for _, h in cols) + " |",
             "|" + "|".join("---" for _ in cols) + "|"]
    for r in rows:
        cells = []
        for key, _ in cols:
            v = r.get(key, "")
            if key == "bank_refresh_s" and r.get("bank_refresh_measured") is False:
                v = f"{v} (projected)"
            cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m src.bench --scale",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--scale", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--sizes", default="1e4,1e5,1e6", help="train series per store")
    p.add_argument("--steps", type=int, default=60, help="training steps per size")
    p.add_argument("--warmup", type=int, default=10, help="steps left out of the timing")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--repeats", type=int, default=2,
                   help="in-memory / packed runs, alternated, at the smallest size (best kept)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--sample", type=int, default=4096, help="series encoded for the rate")
    p.add_argument("--full-refresh", type=float, default=1e4,
                   help="measure the whole refresh up to this N (else project it)")
    p.add_argument("--dir", help="where the stores go (default: a temporary folder)")
    p.add_argument("--keep", action="store_true", help="keep the stores")
    p.add_argument("--json", default="outputs/bench_scale.json", help="rows written here")
    p.add_argument("--one", nargs=2, metavar=("STORE", "MODE"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.one:
        print(json.dumps(run_one(Path(args.one[0]), args.one[1], args.steps, args.warmup,
                                 args.batch_size, args.threads, args.sample,
                                 int(args.full_refresh))))
        return
    from src.machine.hardware import cpu_info

    sizes = sorted(parse_sizes(args.sizes))
    root = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="tsrep_scale_"))
    root.mkdir(parents=True, exist_ok=True)
    machine = cpu_info()
    print(json.dumps({"machine": machine, "threads": args.threads}), flush=True)
    rows: list[dict[str, Any]] = []
    for i, n in enumerate(sizes):
        store = root / f"synthetic_{n}"
        need = store_bytes(n)
        free = shutil.disk_usage(root).free
        if not (store / "manifest.json").is_file() and free < need + SPARE:
            print(f"skipped N={n}: its store needs {need / 1e9:.1f} GB, {root} has "
                  f"{free / 1e9:.1f} GB free", flush=True)
            continue
        write_s = None
        if not (store / "manifest.json").is_file():
            write_s = round(write_synthetic(store, n), 1)
        base = {"store_gb": round(need / 1e9, 3), "write_s": write_s}
        modes = ["memory", "packed"] * args.repeats if i == 0 else ["packed"]
        best: dict[str, dict[str, Any]] = {}
        for mode in modes:
            cmd = [sys.executable, "-m", "src.bench", "--scale", "--one", str(store), mode,
                   "--steps", str(args.steps), "--warmup", str(args.warmup),
                   "--batch-size", str(args.batch_size), "--threads", str(args.threads),
                   "--sample", str(args.sample), "--full-refresh", str(args.full_refresh)]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                raise SystemExit(f"scale benchmark N={n} ({mode}) failed:\n{res.stderr[-3000:]}")
            row = {**base, **json.loads(res.stdout.strip().splitlines()[-1])}
            print(json.dumps(row), flush=True)
            if mode not in best or row["steps_per_s"] > best[mode]["steps_per_s"]:
                best[mode] = row  # the least disturbed run on a shared machine
        rows += list(best.values())
        if not args.keep:
            shutil.rmtree(store)
    if not args.keep and not args.dir:
        shutil.rmtree(root, ignore_errors=True)
    memory = [r for r in rows if r["mode"] == "memory"]
    if memory:
        same = [r for r in rows if r["mode"] == "packed" and r["n_train"] == memory[0]["n_train"]]
        if same:
            ratio = same[0]["steps_per_s"] / memory[0]["steps_per_s"]
            print(f"packed / in-memory steps/s at N={memory[0]['n_train']}: {ratio:.3f}; "
                  f"batch read {same[0]['loader_ms_per_batch']} ms packed, "
                  f"{memory[0]['loader_ms_per_batch']} ms in memory")
    print(table(rows))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": machine, "threads": args.threads,
                               "rows": rows}, indent=2) + "\n")
    print(f"-> {out}")
