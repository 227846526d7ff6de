"""Read + window time and peak memory of dataset=recordings on a synthetic archive, and
BorealTC's loader against the one before it:

    python -m src.bench --recordings archive --root /tmp/arch [--recordings 200]
        [--minutes 60] [--format csv|parquet] [--pack /tmp/arch.store] [--window 2.0]
        [--stride 2.0]
    python -m src.bench --recordings borealtc [--root /work/shared/data/borealtc]
        [--old-ref 39d30ca] [--repeats 5]

archive: writes (once; an existing archive of the same shape is reused) `recordings`
recordings of 3 sensors, imu (20 Hz, 6 channels), motor (10 Hz, 4) and force (50 Hz, 3),
with jittered sample times, and a segments CSV (normal / fault stretches), then loads it in
a fresh process with pack=<dir> (the windows streamed into a packed store) at 50 Hz and
prints one JSON line: seconds (of the load, after the imports), peak RSS (VmHWM) and peak anonymous memory (RssAnon, sampled
every 50 ms: the memory-mapped store's file pages are the page cache's, not the process's).

borealtc: times load_borealtc's default (1.7 s windows, both sensors, split by run) in fresh
processes, alternating the current loader and the one at git `--old-ref` (its
src/data/borealtc.py, run from a temporary copy), and prints the median seconds of each
load (and of its imports, apart).
Both use one thread (OMP_NUM_THREADS=1).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SENSORS = {"imu": (20.0, 6), "motor": (10.0, 4), "force": (50.0, 3)}  # Hz, channels
CHILD = r"""
import json, os, sys, threading, time, warnings
peak = [0]
def sample():
    while True:
        for line in open("/proc/self/status"):
            if line.startswith("RssAnon:"):
                peak[0] = max(peak[0], int(line.split()[1]))
        time.sleep(0.05)
threading.Thread(target=sample, daemon=True).start()
kw = json.loads(sys.argv[1])
t = time.perf_counter()
if kw.pop("_borealtc", False):
    sys.path.insert(0, kw.pop("_path"))
    import importlib
    load = importlib.import_module(kw.pop("_module")).load_borealtc
    warnings.simplefilter("ignore")
else:
    from src.data.recordings import load_recordings as load
imported = time.perf_counter() - t
t = time.perf_counter()
s = load(**kw)
seconds = time.perf_counter() - t
hwm = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")][0]
print("RESULT " + json.dumps({"seconds": seconds, "import_s": imported, "peak_rss_mib": hwm / 1024,
      "peak_anon_mib": peak[0] / 1024, "n_train": len(s.train), "n_test": len(s.test)}))
"""


def make_archive(root: Path, recordings: int, minutes: float, fmt: str = "csv",
                 seed: int = 0) -> Path:
    """root/rec<i>/<sensor>.<fmt> for each sensor of SENSORS over `minutes` (sample times
    jittered by up to 10 % of a step), and root/segments.csv: a fault stretch of a fifth of
    each recording at a random place, normal elsewhere (fault channels oscillate faster)."""
    import pandas as pd

    marker = root / f".made-{recordings}x{minutes}-{fmt}"
    if marker.is_file():
        return root
    rng = np.random.default_rng(seed)
    seconds = minutes * 60.0
    rows = ["recording,start,end,label"]
    for r in range(recordings):
        a = float(rng.uniform(0.1, 0.7)) * seconds
        b = a + 0.2 * seconds
        rows += [f"rec{r},0,{a:.3f},normal", f"rec{r},{a:.3f},{b:.3f},fault",
                 f"rec{r},{b:.3f},{seconds:.3f},normal"]
        for sensor, (hz, channels) in SENSORS.items():
            n = int(seconds * hz) + 1
            t = np.arange(n) / hz + rng.uniform(0, 0.1 / hz, n)
            freq = np.where((t >= a) & (t < b), 3.0, 1.0)
            x = np.sin(2 * np.pi * freq[:, None] * t[:, None] * (1 + np.arange(channels)))
            x += 0.1 * rng.standard_normal(x.shape)
            frame = pd.DataFrame(x.astype(np.float32), columns=[f"c{i}" for i in range(channels)])
            frame.insert(0, "time", t)
            path = root / f"rec{r}" / f"{sensor}.{fmt}"
            path.parent.mkdir(parents=True, exist_ok=True)
            if fmt == "csv":
                frame.to_csv(path, index=False, float_format="%.6f")
            else:
                frame.to_parquet(path, index=False)
        print(f"\rwrote {r + 1}/{recordings} recordings", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    (root / "segments.csv").write_text("\n".join(rows) + "\n")
    marker.touch()
    return root


def run_child(kw: dict) -> dict:
    """CHILD in a fresh interpreter (one thread) with load arguments `kw`; its RESULT."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, "-c", CHILD, json.dumps(kw)], capture_output=True,
                         text=True, cwd=REPO, env=env)
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("RESULT ")]
    if res.returncode or not lines:
        raise SystemExit(f"error: the load failed:\n{res.stderr[-3000:]}")
    return json.loads(lines[-1][7:])


def archive(args: argparse.Namespace) -> None:
    root = Path(args.root)
    t = time.perf_counter()
    make_archive(root, args.recordings, args.minutes, args.format)
    made = time.perf_counter() - t
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    kw = {"root": str(root), "sensors": list(SENSORS), "labels": "segments.csv", "rate": 50.0,
          "window": args.window, "stride": args.stride, "progress": False}
    if args.pack:
        kw["pack"] = args.pack
        subprocess.run(["rm", "-rf", args.pack], check=True)
    out = run_child(kw)
    print(json.dumps({"recordings": args.recordings, "minutes": args.minutes,
                      "sensors": len(SENSORS), "format": args.format,
                      "archive_mib": round(size / 2**20, 1), "made_s": round(made, 1),
                      "pack": bool(args.pack), **{k: round(v, 2) if isinstance(v, float) else v
                                                  for k, v in out.items()}}))


def borealtc(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        old = subprocess.run(["git", "show", f"{args.old_ref}:src/data/borealtc.py"],
                             capture_output=True, text=True, cwd=REPO, check=True).stdout
        Path(tmp, "borealtc_before.py").write_text(old)
        times: dict[str, list[float]] = {"new": [], "old": []}
        imports: dict[str, list[float]] = {"new": [], "old": []}
        for _ in range(args.repeats):
            for which, module in (("old", "borealtc_before"), ("new", "src.data.borealtc")):
                r = run_child({"_borealtc": True, "_path": tmp, "_module": module,
                               "root": args.root})
                times[which].append(r["seconds"])
                imports[which].append(r["import_s"])
    print(json.dumps({"borealtc_default_s": {k: round(statistics.median(v), 3)
                                             for k, v in times.items()},
                      "import_s": {k: round(statistics.median(v), 3) for k, v in imports.items()},
                      "repeats": args.repeats, "old_ref": args.old_ref,
                      "all_s": {k: [round(x, 3) for x in v] for k, v in times.items()}}))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m src.bench --recordings",
                                description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    a = sub.add_parser("archive")
    a.add_argument("--root", required=True)
    a.add_argument("--recordings", type=int, default=200)
    a.add_argument("--minutes", type=float, default=60.0)
    a.add_argument("--format", choices=("csv", "parquet"), default="csv")
    a.add_argument("--pack", default=None, help="pack=<dir> (streamed to a packed store)")
    a.add_argument("--window", type=float, default=2.0)
    a.add_argument("--stride", type=float, default=2.0)
    b = sub.add_parser("borealtc")
    b.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "borealtc"))
    b.add_argument("--old-ref", default="39d30ca")
    b.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    archive(args) if args.what == "archive" else borealtc(args)
