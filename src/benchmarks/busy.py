"""The real training loop on a busy machine: `python -m src.bench --busy [--steps 30]
[--max-seconds 60] [--no-spin] [--overrides k=v,...]`.

With one other process spinning on one core (a `while True: pass` in its own session, pinned
to the last CPU of this process's affinity, as another user's job in another terminal would
be), times `python -m src.train`'s training loop (the default config: BasicMotions TS-Rep,
its callbacks but the progress bar and the
learning-rate monitor, no logger, no scoring) at threads=1, threads=2, threads=null (the
default: src.machine.threads.choose) and threads=2 with libgomp's own spinning wait policy
(GOMP_SPINCOUNT=300000, its default; what this package ran with before OMP_WAIT_POLICY=
passive), each in a fresh process. Prints one JSON line per variant (median s/step over the
steps after `WARMUP`, the load average before it) and a summary line with the ratios to
threads=1. A variant stops after --max-seconds (the spinning one would take minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

WARMUP = 5
# (name, extra overrides, environment changes: None removes the variable)
VARIANTS: tuple[tuple[str, list[str], dict[str, str | None]], ...] = (
    ("threads=1", ["threads=1"], {}),
    ("threads=2", ["threads=2"], {}),
    ("threads=null", ["threads=null"], {}),
    ("threads=2 spin-wait", ["threads=2"], {"OMP_WAIT_POLICY": None, "GOMP_SPINCOUNT": "300000"}),
)
SPIN = "while True: pass"


def _spinner(cpu: int) -> subprocess.Popen:
    """A process in its own session spinning on `cpu`."""
    code = f"import os\nos.sched_setaffinity(0, {{{cpu}}})\n{SPIN}"
    return subprocess.Popen([sys.executable, "-c", code], start_new_session=True)


def time_loop(overrides: list[str], steps: int, max_seconds: float) -> dict:
    """Train `steps` + WARMUP steps of the default config with `overrides` in this process;
    the median seconds per step after WARMUP (training stops after max_seconds)."""
    import lightning as L
    import torch
    from hydra import compose, initialize_config_dir

    from src.io.paths import CONF
    from src.machine.threads import choose, torch_default
    from src.run.build import build_callbacks, build_datamodule, build_system, fit, seed_run

    with initialize_config_dir(str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=[f"trainer.max_steps={steps + WARMUP}",
                                           "callbacks.clusterability=null",
                                           "callbacks.progress=null", "callbacks.lr_monitor=null",
                                           *overrides])
    choice = choose(cfg.get("threads"), torch_default())
    seed_run(cfg)
    torch.set_num_threads(choice.n)
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)

    class Times(L.Callback):
        def __init__(self) -> None:
            self.ends: list[float] = []

        def on_train_batch_end(self, trainer, *args) -> None:
            self.ends.append(time.perf_counter())
            if len(self.ends) > WARMUP + 1 and self.ends[-1] - self.ends[WARMUP] > max_seconds:
                trainer.should_stop = True

    times = Times()
    callbacks = [*build_callbacks(cfg).values(), times]
    fit(cfg, system, dm, callbacks, False, f"/tmp/tsrep-bench-busy-{os.getpid()}",
        enable_progress_bar=False)
    ends = times.ends[WARMUP:]
    per_step = [b - a for a, b in zip(ends[:-1], ends[1:], strict=True)]
    return {"threads": torch.get_num_threads(), "why": choice.reason,
            "steps_timed": len(per_step), "s_per_step": round(statistics.median(per_step), 4),
            "wait_policy": os.environ.get("OMP_WAIT_POLICY"),
            "gomp_spincount": os.environ.get("GOMP_SPINCOUNT")}


def _variant(name: str, overrides: list[str], env: dict[str, str | None], args) -> dict:
    cmd = [sys.executable, "-m", "src.bench", "--busy", "--one", ",".join(overrides),
           "--steps", str(args.steps), "--max-seconds", str(args.max_seconds)]
    load = os.getloadavg()[0]
    environ = {**os.environ, **{k: v for k, v in env.items() if v is not None}}
    for key in (k for k, v in env.items() if v is None):
        environ.pop(key, None)
    res = subprocess.run(cmd, capture_output=True, text=True, env=environ)
    if res.returncode != 0:
        raise SystemExit(f"error: the busy benchmark's {name} run failed:\n{res.stderr[-2000:]}")
    return {"variant": name, **json.loads(res.stdout.strip().splitlines()[-1]),
            "load_1min_before": round(load, 2)}


def main(argv: list[str]) -> None:
    p = argparse.ArgumentParser(prog="python -m src.bench --busy", description=__doc__.split("\n\n")[0])
    p.add_argument("--busy", action="store_true")
    p.add_argument("--steps", type=int, default=30, help="timed steps per variant")
    p.add_argument("--max-seconds", type=float, default=60.0, help="time limit per variant")
    p.add_argument("--no-spin", action="store_true", help="no spinning process (the baseline)")
    p.add_argument("--overrides", default="", help="more overrides for every variant, k=v,...")
    p.add_argument("--one", help=argparse.SUPPRESS)  # internal: one variant in this process
    args = p.parse_args(argv)
    if args.one is not None:
        overrides = [o for o in (args.one + "," + args.overrides).split(",") if o]
        print(json.dumps(time_loop(overrides, args.steps, args.max_seconds)))
        return
    from src.machine.hardware import cpu_model
    from src.machine.threads import usable_cores

    cpus = sorted(os.sched_getaffinity(0))
    spinner = None if args.no_spin else _spinner(cpus[-1])
    print(json.dumps({"shape": "busy", "cpu": cpu_model(), "cores": usable_cores(),
                      "spinning_on_cpu": None if spinner is None else cpus[-1]}), flush=True)
    try:
        rows = []
        for name, overrides, env in VARIANTS:
            extra = [o for o in args.overrides.split(",") if o]
            rows.append(_variant(name, overrides + extra, env, args))
            print(json.dumps(rows[-1]), flush=True)
    finally:
        if spinner is not None:
            spinner.kill()
            spinner.wait()
    one = rows[0]["s_per_step"]
    print(json.dumps({"summary": "s/step relative to threads=1 (1.0: as fast)",
                      **{r["variant"]: round(r["s_per_step"] / one, 2) for r in rows}}))
