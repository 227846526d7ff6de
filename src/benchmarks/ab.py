"""Interleaved A/B timing of one setting of our training step: `python -m src.bench --ab
<setting>=<a>,<b>[,...] [--shapes basicmotions,japanesevowels] [--steps 60] [--threads 1]`.

Every variant steps its own copy of the same encoder through the same batches (src.benchmarks.step's
shapes and views); at each batch the variants run one after the other, in an order that
alternates from batch to batch (the first of a pair ran measurably slower: without it,
identical settings differed by 8 %). Reported per variant: the median CPU time of the
process' thread per step (`time.thread_time`, robust to other jobs on the other cores;
`--wall` for wall time, which `threads` needs) over all batches but the first 3, and the
largest relative loss difference to the first variant.

Settings: `dead_taps=drop,keep` (src.models.encoder.live_taps, or every tap except where the
1x1 collapse applies), `leaky=inplace,copy` (the blocks' LeakyReLU in place, or out of place
as before 2026-12-17), `adam=foreach,fused` (the multi-tensor Adam of every model's config, or
torch's fused CPU kernel), `wnorm_cache=off,on` (the weight-norm weights computed once per step
under `parametrize.cached()`, not once per length bucket), `call_cost=<n>,...`
(src.models.buckets.CALL_COST), `threads=<n>,...` (torch threads; use --wall).
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor
from torch.nn.utils import parametrize

from src.benchmarks.step import SHAPES, make_shape, make_views, ours_step, paper_encoder
from src.models import buckets, encoder

LIVE_TAPS = encoder.live_taps
BLOCK_FORWARD = encoder.CausalBlock.forward


def _leaky_copy(self: encoder.CausalBlock, x: Tensor) -> Tensor:
    """CausalBlock.forward before 2026-12-17: LeakyReLU out of place. The same values;
    leaky=copy times it."""
    h = F.leaky_relu(self.conv1(x), self.negative_slope)
    h = F.leaky_relu(self.conv2(h), self.negative_slope)
    return h + self.residual(x)


def _keep(kernel_size: int, dilation: int, length: int) -> int:
    """live_taps of the encoder before 2026-12-17: every tap unless only one is live (the
    1x1 collapse). The same values; dead_taps=keep times it."""
    live = LIVE_TAPS(kernel_size, dilation, length)
    return live if live == 1 else kernel_size


def _cached_step(enc, opt, views) -> Tensor:
    """ours_step with the weight-norm weights computed once for all of the step's buckets."""
    with parametrize.cached():
        return ours_step(enc, opt, views)


# Settings that live in a variant's own optimiser or step function, not in a module global:
# {setting: {value: (Adam keyword arguments, step function)}}.
PER_VARIANT = {
    "adam": {"foreach": ({"foreach": True}, ours_step),
             "fused": ({"foreach": False, "fused": True}, ours_step)},
    "wnorm_cache": {"off": ({"foreach": True}, ours_step),
                    "on": ({"foreach": True}, _cached_step)},
}
DEFAULT_VARIANT = ({"foreach": True}, ours_step)


def _setter(setting: str, value: str) -> Callable[[], None]:
    """A function that puts `setting` to `value` for the steps that follow."""
    if setting in PER_VARIANT:
        if value not in PER_VARIANT[setting]:
            raise SystemExit(f"{setting} takes {' or '.join(PER_VARIANT[setting])}; "
                             f"got {value!r}")
        return lambda: None  # the variant's optimiser and step function carry it
    if setting == "dead_taps":
        if value not in ("drop", "keep"):
            raise SystemExit(f"dead_taps takes drop or keep; got {value!r}")
        return lambda: setattr(encoder, "live_taps", LIVE_TAPS if value == "drop" else _keep)
    if setting == "leaky":
        if value not in ("inplace", "copy"):
            raise SystemExit(f"leaky takes inplace or copy; got {value!r}")
        return lambda: setattr(encoder.CausalBlock, "forward",
                               BLOCK_FORWARD if value == "inplace" else _leaky_copy)
    if setting == "call_cost":
        return lambda: setattr(buckets, "CALL_COST", int(value))
    if setting == "threads":
        return lambda: torch.set_num_threads(int(value))
    raise SystemExit(f"unknown setting {setting!r}; choose dead_taps, leaky, adam, "
                     "wnorm_cache, call_cost or threads")


def ab(shape_name: str, setting: str, values: list[str], steps: int, wall: bool) -> dict:
    """The A/B of one shape: {"shape", "setting", "<value>_ms": median, "max_rel_loss_diff"}."""
    shape = make_shape(shape_name)
    views = make_views(shape, steps)
    base = paper_encoder(shape.series[0].shape[1])
    setters = [_setter(setting, v) for v in values]
    encoders = [copy.deepcopy(base) for _ in values]
    variants = [PER_VARIANT.get(setting, {}).get(v, DEFAULT_VARIANT) for v in values]
    optims = [torch.optim.Adam(e.parameters(), lr=1e-3, **kw)
              for e, (kw, _) in zip(encoders, variants, strict=True)]
    step_fns = [fn for _, fn in variants]
    times: list[list[float]] = [[] for _ in values]
    losses: list[list[float]] = [[] for _ in values]
    clock = time.perf_counter if wall else time.thread_time
    for i, batch in enumerate(views):
        order = range(len(values)) if i % 2 else reversed(range(len(values)))
        for k in order:
            setters[k]()
            start = clock()
            loss = step_fns[k](encoders[k], optims[k], batch)
            if i >= 3:
                times[k].append(clock() - start)
            losses[k].append(float(loss))
    out: dict = {"shape": shape_name, "setting": setting, "steps": steps,
                 "clock": "wall" if wall else "thread_cpu", "threads": torch.get_num_threads()}
    for v, t in zip(values, times, strict=True):
        out[f"{v}_ms"] = round(1000 * statistics.median(t), 2)
    out["max_rel_loss_diff"] = max(
        abs(a - b) / max(abs(a), 1e-12) for other in losses[1:]
        for a, b in zip(losses[0], other, strict=True)) if len(values) > 1 else 0.0
    setters[0]()
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m src.bench --ab",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("ab", metavar="SETTING=A,B", help="e.g. dead_taps=drop,keep")
    p.add_argument("--shapes", default="basicmotions,japanesevowels")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--wall", action="store_true", help="wall time instead of thread CPU time")
    args = p.parse_args(argv)
    setting, _, values = args.ab.partition("=")
    if not values or "," not in values:
        raise SystemExit(f"expected setting=a,b[,...]; got {args.ab!r}")
    if setting == "threads" and not args.wall:
        raise SystemExit("threads=... needs --wall (thread CPU time does not see the "
                         "other threads)")
    torch.set_num_threads(args.threads)
    for name in args.shapes.split(","):
        if name not in SHAPES:
            raise SystemExit(f"unknown shape {name!r}; choose from {SHAPES}")
        print(json.dumps(ab(name, setting, values.split(","), args.steps, args.wall)),
              flush=True)
