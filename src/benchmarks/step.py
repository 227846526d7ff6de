"""Training-step and encoding benchmark against the reference formulation.

`python -m src.bench [--quick] [--shapes qcat6,basicmotions,wmr_varying,japanesevowels]`
(`python -m src.bench --scale`: the out-of-core scale benchmark, src.benchmarks.scale;
`python -m src.bench --busy`: the training loop at 1 and 2 threads with one core busy,
src.benchmarks.busy)
prints one JSON object per line: the machine (CPU model, ISA flags, oneDNN / MKL versions,
threads: src.machine.hardware.cpu_info; fp32 matmul GFLOP/s), then per shape, then the NN bank
search times. The baseline, written here, computes what the reference implementation
does: float64, symmetric padding then chopping, three encoder passes per step (anchor,
positive, negatives), and one series at a time for varying-length batches. Same weights,
same batches; warm-up steps excluded; median over steps. Each shape runs in its own process
so that peak_rss_mb is that shape's.
"""

from __future__ import annotations

import argparse
import copy
import json
import resource
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch

from src.benchmarks.reference import reference_forward
from src.data.batch import SeriesBatch, pad_series
from src.data.series import SeriesSet
from src.losses.triplet import triplet_loss
from src.machine.hardware import cpu_info
from src.models.buckets import encode_bucketed
from src.models.encoder import CausalCNNEncoder, live_taps
from src.models.represent import encode_set
from src.sampling.tsrep import TSRepSampler
from src.sampling.views import TripletViews

SHAPES = ("qcat6", "basicmotions", "wmr_varying", "japanesevowels")


@dataclass
class Shape:
    name: str
    series: list[np.ndarray]
    batch_size: int


def make_shape(name: str, seed: int = 0) -> Shape:
    """The benchmark's data: synthetic at the paper's dataset shapes, real where bundled."""
    rng = np.random.default_rng(seed)
    if name == "qcat6":
        return Shape(name, [rng.standard_normal((400, 22), dtype=np.float32)
                            for _ in range(384)], 64)
    if name == "wmr_varying":
        return Shape(name, [rng.standard_normal((int(t), 6), dtype=np.float32)
                            for t in rng.integers(100, 441, 800)], 64)
    if name in ("basicmotions", "japanesevowels"):
        from src.data.aeon_bundled import load_aeon
        from src.data.standardise import channel_stats, standardise

        train = load_aeon({"basicmotions": "BasicMotions",
                           "japanesevowels": "JapaneseVowels"}[name]).train
        train = standardise(train, *channel_stats(train))
        return Shape(name, train.series, 8 if name == "basicmotions" else 64)
    raise ValueError(f"unknown shape {name!r}; choose from {SHAPES}")


def paper_encoder(in_channels: int) -> CausalCNNEncoder:
    torch.manual_seed(0)
    return CausalCNNEncoder(in_channels, channels=40, depth=10, reduced_size=80, out_dim=100,
                            kernel_size=3, negative_slope=0.01)


def make_views(shape: Shape, n: int, seed: int = 0) -> list[TripletViews]:
    g = torch.Generator().manual_seed(seed)
    sampler = TSRepSampler(0.3, 0.7)
    out = []
    for _ in range(n):
        idx = torch.randperm(len(shape.series), generator=g)[: shape.batch_size]
        x, lengths = pad_series([shape.series[i] for i in idx])
        batch = SeriesBatch(x, lengths, torch.zeros(len(idx), dtype=torch.long), idx)
        out.append(sampler(batch, g))
    return out


def encoder_flops(encoder: CausalCNNEncoder, lengths: list[int]) -> float:
    """Forward FLOPs that the mathematics needs for views of these lengths: convolution taps
    that can touch a valid step (a tap reaching before the series start multiplies zeros),
    residual 1x1 convs, and the final linear layer."""
    total = 0.0
    for t in lengths:
        for block in encoder.network:
            for conv in (block.conv1, block.conv2):
                w = conv.conv.weight
                taps = live_taps(conv.kernel_size, conv.dilation, t)
                total += 2.0 * w.shape[0] * w.shape[1] * taps * t
            if isinstance(block.residual, torch.nn.Conv1d):
                total += 2.0 * block.residual.in_channels * block.residual.out_channels * t
        total += 2.0 * encoder.linear.in_features * encoder.linear.out_features
    return total


def ours_step(encoder, opt, views: TripletViews) -> torch.Tensor:
    opt.zero_grad(set_to_none=True)
    z = encode_bucketed(encoder, views.x, views.lengths, 4)
    loss = triplet_loss(*views.split(z))
    loss.backward()
    opt.step()
    return loss.detach()


def _crop(views: TripletViews, rows: range) -> list[torch.Tensor]:
    return [views.x[r, : int(views.lengths[r])] for r in rows]


def baseline_step(encoder, opt, views: TripletViews, varying: bool) -> torch.Tensor:
    """The reference's step: float64, symmetric pad + chop, three passes, per-sample loop
    when lengths vary."""
    opt.zero_grad(set_to_none=True)
    b = views.n_anchor
    parts = []
    for rows in (range(0, b), range(b, 2 * b), range(2 * b, 3 * b)):
        crops = [c.double() for c in _crop(views, rows)]
        if varying:
            parts.append(torch.cat([reference_forward(encoder, c[None]) for c in crops]))
        else:
            parts.append(reference_forward(encoder, torch.stack(crops)))
    loss = triplet_loss(*parts)
    loss.backward()
    opt.step()
    return loss.detach()


def _median_time(fn, items, warmup: int) -> float:
    times = []
    for i, item in enumerate(items):
        start = time.perf_counter()
        fn(item)
        if i >= warmup:
            times.append(time.perf_counter() - start)
    return statistics.median(times)


def matmul_gflops(n: int = 1024, reps: int = 20) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(3):
        a @ b
    start = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2.0 * n**3 * reps / (time.perf_counter() - start) / 1e9


def bench_shape(name: str, steps: int, warmup: int, gflops: float, bf16: bool = False) -> dict:
    shape = make_shape(name)
    varying = len({s.shape[0] for s in shape.series}) > 1
    enc = paper_encoder(shape.series[0].shape[1])
    ref = copy.deepcopy(enc).double()
    views = make_views(shape, steps + warmup)

    with torch.no_grad():  # same weights, same batch: same loss (float32 vs float64)
        ours_loss = float(triplet_loss(*views[0].split(enc(views[0].x, views[0].lengths))))
        b = views[0].n_anchor
        ref_parts = [torch.cat([reference_forward(ref, c.double()[None])
                                for c in _crop(views[0], rows)])
                     for rows in (range(0, b), range(b, 2 * b), range(2 * b, 3 * b))]
        ref_loss = float(triplet_loss(*ref_parts))

    opt = torch.optim.Adam(enc.parameters(), lr=1e-3, foreach=True)  # as conf/model/tsrep.yaml
    ref_opt = torch.optim.Adam(ref.parameters(), lr=1e-3)
    ours = _median_time(lambda v: ours_step(enc, opt, v), views, warmup)
    base = _median_time(lambda v: baseline_step(ref, ref_opt, v, varying), views, warmup)

    extra = {}
    if bf16:  # trainer.precision=bf16-mixed: the same step under CPU bf16 autocast
        bf_enc = paper_encoder(shape.series[0].shape[1])
        bf_opt = torch.optim.Adam(bf_enc.parameters(), lr=1e-3, foreach=True)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            with torch.no_grad():
                bf_loss = float(triplet_loss(*views[0].split(bf_enc(views[0].x, views[0].lengths))))
            bf = _median_time(lambda v: ours_step(bf_enc, bf_opt, v), views, warmup)
        extra = {"ours_bf16_s_per_step": round(bf, 4), "bf16_speedup": round(ours / bf, 2),
                 "loss_bf16": round(bf_loss, 6)}

    flops = 3.0 * statistics.median(encoder_flops(enc, v.lengths.tolist()) for v in views)
    limit_s = flops / (gflops * 1e9)

    series = SeriesSet(shape.series, None, [], source=name)
    encode_set(enc, series, 256)  # warm-up
    start = time.perf_counter()
    encode_set(enc, series, 256)
    per_s = len(series) / (time.perf_counter() - start)
    return {
        "shape": name, "batch_size": shape.batch_size, "channels": shape.series[0].shape[1],
        "lengths": [min(s.shape[0] for s in shape.series), max(s.shape[0] for s in shape.series)],
        "baseline_s_per_step": round(base, 4), "ours_s_per_step": round(ours, 4),
        "ratio": round(base / ours, 2), "flops_per_step": flops,
        "flop_limited_s_per_step": round(limit_s, 4), "limit_fraction": round(limit_s / ours, 3),
        "loss_ours": round(ours_loss, 6), "loss_baseline": round(ref_loss, 6), **extra,
        "encode_series_per_s": round(per_s, 1),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "threads": torch.get_num_threads(),
    }


def bench_bank(sizes: list[int], queries: int = 64, dim: int = 100, reps: int = 3) -> dict:
    """Seconds per exact L1 search of `queries` rows, the batch excluded, with each backend
    (faiss: `bank_search_s_n<N>`, the default; torch.cdist chunks: `bank_search_torch_s_n<N>`)."""
    from src.models.bank import NNBank

    out = {}
    for n in sizes:
        values = torch.randn(n, dim)
        q = torch.randn(queries, dim)
        exclude = torch.arange(queries)
        found = {}
        for search, key in (("faiss", "bank_search_s_n"), ("torch", "bank_search_torch_s_n")):
            bank = NNBank(n, dim, 65536, search)
            bank.replace_all(values)
            found[search] = bank.nearest(q, exclude)
            start = time.perf_counter()
            for _ in range(reps):
                bank.nearest(q, exclude)
            out[f"{key}{n}"] = round((time.perf_counter() - start) / reps, 4)
            del bank
        out[f"bank_same_result_n{n}"] = bool(torch.equal(found["faiss"], found["torch"]))
    out["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    return out


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer steps, smaller bank sizes")
    p.add_argument("--shapes", default=",".join(SHAPES))
    p.add_argument("--profile", metavar="SHAPE", help="print a torch profile of one of our steps")
    p.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    p.add_argument("--bf16", action="store_true",
                   help="also time our step under bf16 autocast (trainer.precision=bf16-mixed)")
    p.add_argument("--one", help=argparse.SUPPRESS)  # internal: run one shape in this process
    p.add_argument("--gflops", type=float, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    steps, warmup = (3, 1) if args.quick else (7, 2)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.profile:
        shape = make_shape(args.profile)
        enc = paper_encoder(shape.series[0].shape[1])
        opt = torch.optim.Adam(enc.parameters(), lr=1e-3, foreach=True)
        views = make_views(shape, 2)
        ours_step(enc, opt, views[0])
        with torch.autograd.profiler.profile() as prof:
            ours_step(enc, opt, views[1])
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))
        return
    if args.one:
        if args.one == "bank":
            sizes = [10**4, 10**5] if args.quick else [10**4, 10**5, 10**6]
            print(json.dumps({"shape": "nn_bank", **bench_bank(sizes)}))
        else:
            print(json.dumps(bench_shape(args.one, steps, warmup, args.gflops, args.bf16)))
        return
    gflops = matmul_gflops()
    print(json.dumps({"shape": "machine", **cpu_info(), "matmul_fp32_gflops": round(gflops, 1),
                      "threads": torch.get_num_threads()}), flush=True)
    for name in [*args.shapes.split(","), "bank"]:
        cmd = [sys.executable, "-m", "src.bench", "--one", name, "--gflops", str(gflops)]
        cmd += ["--quick"] if args.quick else []
        cmd += ["--bf16"] if args.bf16 else []
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise SystemExit(f"benchmark of {name} failed:\n{res.stderr[-2000:]}")
        print(res.stdout.strip(), flush=True)
