"""Streaming encoder benchmark: `python -m src.bench --stream [--quick] [--channels 6,22]
[--window 2048]`; online detection on BorealTC: `python -m src.bench --stream --online
<run_dir> [--root data/borealtc] [--every 5]`.

At 1 thread (torch and BLAS), for the paper's encoder (40 channels, depth 10, reduced 80,
L = 100; random weights, src.benchmarks.step.paper_encoder) on 6 and on 22 input channels: µs per
sample of StreamingEncoder.push at chunk 1 and chunk 16, without a window and with
window=W; the same for the TorchScript step module (src/stream/step_export.py); the state
in bytes; and the naive way to answer after each sample, re-encoding the last W samples
(one forward of a (1, W, C) series per sample, torch, no gradient). Prints one JSON line per
channel count (after one for the machine): times (median of repeats), FLOPs per sample of
each path (the convolution taps that read a valid step, residuals, the head) and the
ratios naive / streaming of time and of FLOPs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from src.benchmarks.step import encoder_flops, paper_encoder


def _stream_flops(encoder) -> float:
    """FLOPs of one streaming step: every tap of every convolution, residual 1x1 convs,
    the pooling max and the head."""
    total = 0.0
    for block in encoder.network:
        for conv in (block.conv1, block.conv2):
            w = conv.conv.weight
            total += 2.0 * w.shape[0] * w.shape[1] * w.shape[2]
        if isinstance(block.residual, torch.nn.Conv1d):
            total += 2.0 * block.residual.in_channels * block.residual.out_channels
    return total + encoder.linear.in_features + 2.0 * encoder.linear.in_features * \
        encoder.linear.out_features


def _per_sample_us(push, x: np.ndarray, chunk: int, repeats: int) -> float:
    """Median over repeats of the µs per sample of pushing x in chunks of `chunk`."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for i in range(0, len(x) - chunk + 1, chunk):
            push(x[i:i + chunk])
        times.append((time.perf_counter() - start) / (len(x) // chunk * chunk))
    return statistics.median(times) * 1e6


def bench_channels(channels: int, window: int, samples: int, repeats: int,
                   naive_reps: int) -> dict:
    from src.models.streaming import StreamingEncoder
    from src.stream.step_export import step_module

    enc = paper_encoder(channels).eval()
    rng = np.random.default_rng(0)
    x = rng.standard_normal((samples, channels)).astype(np.float32)
    warm = rng.standard_normal((window, channels)).astype(np.float32)
    out: dict = {"shape": f"stream_c{channels}", "channels": channels, "window": window,
                 "encoder": "40 channels, depth 10, reduced 80, L 100"}
    for name, w in (("stream", None), ("stream_window", window)):
        s = StreamingEncoder(enc, window=w)
        s.push(warm)  # a stream already W samples in (the buffers shifted, a full window)
        out[f"{name}_state_bytes"] = s.state_bytes
        for chunk in (1, 16):
            out[f"{name}_us_per_sample_chunk{chunk}"] = round(
                _per_sample_us(s.push, x, chunk, repeats), 1)
    scripted = torch.jit.script(step_module(enc))
    state = scripted.initial_state()
    with torch.no_grad():
        _, state = scripted(torch.from_numpy(warm), state)
        box = [state]

        def step(chunk: np.ndarray) -> None:
            box[0] = scripted(torch.from_numpy(chunk), box[0])[1]

        for chunk in (1, 16):
            out[f"torchscript_step_us_per_sample_chunk{chunk}"] = round(
                _per_sample_us(step, x, chunk, repeats), 1)
        out["torchscript_state_bytes"] = int(state.numel() * 4)
        # naive: the representation of the last W samples, re-encoded for each new sample
        series = torch.from_numpy(np.concatenate([warm, x]))
        lengths = torch.tensor([window])
        enc(series[None, :window], lengths)  # warm-up
        times = []
        for i in range(naive_reps):
            start = time.perf_counter()
            enc(series[None, i + 1:i + 1 + window], lengths)
            times.append(time.perf_counter() - start)
    naive_us = statistics.median(times) * 1e6
    stream_flops = _stream_flops(enc)
    naive_flops = encoder_flops(enc, [window])
    out.update({
        "naive_us_per_sample": round(naive_us, 1),
        "stream_flops_per_sample": stream_flops, "naive_flops_per_sample": naive_flops,
        "flop_ratio_naive_over_stream": round(naive_flops / stream_flops, 1),
        "time_ratio_naive_over_stream_chunk1": round(
            naive_us / out["stream_us_per_sample_chunk1"], 1),
        "time_ratio_naive_over_stream_window_chunk1": round(
            naive_us / out["stream_window_us_per_sample_chunk1"], 1),
        "threads": torch.get_num_threads()})
    return out


def online_borealtc(run_dir: str, root: str | None = None, every: int = 5) -> dict:
    """Online detection on BorealTC with a run trained on its windows (split by run) with
    dataset.eval.nominal_class set, so that the run stores its detector. The run's test
    runs, whole (the same split: load_borealtc with windows=null), are replayed through
    `python -m src.monitor`'s code (src.stream.replay.monitor_run) at the run's rate, window = the
    run's training window, scored every `every` samples:
      - every nominal test run alone: false alarms per hour;
      - every other test run after a nominal test run (cycled), the terrain changing at
        the junction: detection (an alarm within the anomalous run or the W - 1 samples
        after it) and its delay from the junction.
    Three rules: the stored 3-sigma bounds (fit on instance representations of training
    windows, zero left context) on the streaming windows (context=full) and on each window
    encoded alone (context=window, as the detector was fit), and context=full with
    `threshold=` set to the upper 3-sigma bound of the scores of the nominal *train* runs
    replayed through the same stream (no test data is used to set it)."""
    import io
    import tempfile
    import warnings
    from pathlib import Path

    import pandas as pd

    from src.api import TSRep
    from src.data.borealtc import load_borealtc
    from src.evaluation.detector import Detector
    from src.run.load import load_config
    from src.stream.replay import ARGS, monitor_run

    cfg = load_config(run_dir)
    loader = cfg.dataset.loader
    detector = Detector.load(run_dir)
    nominal = detector.nominal_class
    rate = float(loader.rate)
    window = int(round(float(cfg.dataset.windows) * rate))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the runs with a missing file, skipped and counted
        splits = load_borealtc(root or loader.root, sensors=list(loader.sensors), rate=rate,
                               windows=None, split=str(loader.split),
                               test_fraction=float(loader.test_fraction),
                               split_seed=int(loader.split_seed), span=str(loader.span))
    test = splits.test
    names = list(test.channels)
    runs = [(test.name(i), test.class_names[test.labels[i]], np.asarray(test.series[i]))
            for i in range(len(test))]
    nominal_runs = [r for r in runs if r[1] == nominal]
    other_runs = [r for r in runs if r[1] != nominal]

    # the stream-calibrated threshold: nominal train runs through the windowed stream
    model = TSRep.from_run(run_dir)
    train = splits.train
    scores = []
    for i in range(len(train)):
        if train.class_names[train.labels[i]] == nominal and len(train.series[i]) >= window:
            z = model.stream(window=window).push(train.series[i])[window - 1::every]
            scores.append(detector.score(z))
    scores = np.concatenate(scores)
    calibrated = float(scores.mean() + 3 * scores.std())

    def replay(parts: list[tuple[str, str, np.ndarray]], folder: Path,
               threshold: float | None, context: str) -> dict:
        x = np.concatenate([p[2] for p in parts])
        frame = pd.DataFrame(x, columns=names)
        frame.insert(0, "time", np.arange(len(x)) / rate)
        frame["label"] = np.concatenate([[p[1]] * len(p[2]) for p in parts])
        path = folder / "replay.csv"
        frame.to_csv(path, index=False)
        args = {**ARGS, "run_dir": run_dir, "input": str(path), "window": window,
                "every": every, "label_column": "label", "rate": rate,
                "threshold": threshold, "context": context}
        return monitor_run(args, out=io.StringIO())["labelled"]

    out: dict = {"shape": "online_borealtc", "run_dir": str(run_dir), "nominal": nominal,
                 "rate_hz": rate, "window_steps": window, "every": every,
                 "nominal_test_runs": len(nominal_runs), "other_test_runs": len(other_runs)}
    with tempfile.TemporaryDirectory() as tmp:
        for rule, threshold, context in (("stored_bounds", None, "full"),
                                         ("stored_bounds_context_window", None, "window"),
                                         ("stream_calibrated", calibrated, "full")):
            false, hours = 0, 0.0
            for r in nominal_runs:
                lab = replay([r], Path(tmp), threshold, context)
                false += lab["false_alarms"]
                hours += lab["nominal_hours"]
            per: dict[str, dict] = {}
            for i, r in enumerate(other_runs):
                lab = replay([nominal_runs[i % len(nominal_runs)], r], Path(tmp), threshold,
                             context)
                d = per.setdefault(r[1], {"runs": 0, "detected": 0, "delays_s": []})
                d["runs"] += 1
                d["detected"] += lab["detected"]
                d["delays_s"] += lab["delay_s"] or []
            for d in per.values():
                d["median_delay_s"] = (round(float(np.median(d["delays_s"])), 2)
                                       if d["delays_s"] else None)
                d["delays_s"] = [round(v, 2) for v in d["delays_s"]]
            delays = [v for d in per.values() for v in d["delays_s"]]
            out[rule] = {
                "context": context, "threshold": (None if threshold is None else round(threshold, 4)),
                "bounds": [round(b, 4) for b in detector.bounds],
                "nominal_minutes": round(hours * 60, 2), "false_alarms": false,
                "false_alarms_per_hour": round(false / hours, 1) if hours else None,
                "detected": f"{sum(d['detected'] for d in per.values())}/{len(other_runs)}",
                "median_delay_s": round(float(np.median(delays)), 2) if delays else None,
                "per_terrain": per}
    return out


def main(argv: list[str] | None = None) -> None:
    from src.machine.hardware import cpu_info

    p = argparse.ArgumentParser(prog="python -m src.bench --stream",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--stream", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--quick", action="store_true", help="fewer samples and repeats")
    p.add_argument("--channels", default="6,22", help="input channel counts (default 6,22)")
    p.add_argument("--window", type=int, default=2048, help="W of the naive re-encoding and "
                   "of the windowed stream (default 2048)")
    p.add_argument("--online", metavar="RUN_DIR", help="online detection on BorealTC with "
                   "this run (trained with dataset.eval.nominal_class) instead")
    p.add_argument("--root", help="the BorealTC folder (default: the run's dataset.root)")
    p.add_argument("--every", type=int, default=5, help="--online: score every N samples")
    args = p.parse_args(argv)
    if args.online:
        torch.set_num_threads(1)
        with threadpool_limits(limits=1):
            print(json.dumps(online_borealtc(args.online, args.root, args.every)), flush=True)
        return
    samples, repeats, naive = (320, 2, 5) if args.quick else (2048, 3, 20)
    torch.set_num_threads(1)
    with threadpool_limits(limits=1):
        print(json.dumps({"shape": "machine", **cpu_info(), "threads": 1}), flush=True)
        for c in (int(v) for v in args.channels.split(",")):
            print(json.dumps(bench_channels(c, args.window, samples, repeats, naive)),
                  flush=True)


if __name__ == "__main__":
    main()
