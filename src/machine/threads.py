"""How many torch threads a run trains with, and an OpenMP wait policy that degrades
gracefully when other processes share the cores.

Why a busy core collapses a 2-thread run (docs/performance.md, "Threads on a busy machine"):
every small operation of the step (a convolution of 40 channels, an element-wise op) is an
OpenMP parallel region that ends only when *both* threads have done their half. When a
thread shares its core with another process, the region waits until the scheduler gives
that thread the core back, several hundred times per step. libgomp's default makes it worse:
a worker spins ~300,000 times after each region before it sleeps, so it uses up its share
of the busy core spinning, and is descheduled when the next region needs it (measured on
2 cores with one busy: 2 threads 70-85x slower than one thread with libgomp's default, 5-7x
with a passive wait policy; one thread ran at its idle speed).

So the package (src/__init__.py, before torch is imported) sets OMP_WAIT_POLICY=passive
where the user has not set it (set_wait_policy), and `threads=null` trains on the cores that
are free when training starts (choose), not on every core.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

# The environment variable that makes OpenMP workers sleep, not spin, between regions. It is
# read once, when libgomp is loaded (at `import torch`), so it must be set before.
WAIT_POLICY = "OMP_WAIT_POLICY"
# The variables with which the user chooses the wait behaviour; any of them set: left alone.
WAIT_VARS = (WAIT_POLICY, "GOMP_SPINCOUNT", "KMP_BLOCKTIME")
# Seconds over which /proc/stat is sampled for the other processes' CPU use.
SAMPLE_S = 1.0
# A core counts as taken when other processes use more than this fraction of it.
TAKEN = 0.5


def set_wait_policy(environ: os._Environ | dict[str, str] = os.environ) -> bool:
    """Set OMP_WAIT_POLICY=passive unless the user set one of WAIT_VARS; True if set here."""
    if any(v in environ for v in WAIT_VARS):
        return False
    environ[WAIT_POLICY] = "passive"
    return True


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity mask; os.cpu_count() elsewhere)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _cpu_times(cpus: set[int]) -> tuple[float, float] | None:
    """(busy, total) jiffies summed over `cpus` from /proc/stat (None where not readable)."""
    busy = total = 0.0
    try:
        with open("/proc/stat", encoding="ascii") as f:
            for line in f:
                name, *fields = line.split()
                if not (name.startswith("cpu") and name[3:].isdigit() and int(name[3:]) in cpus):
                    continue
                values = [float(v) for v in fields[:8]]  # user nice system idle iowait irq softirq steal
                total += sum(values)
                busy += sum(values) - values[3] - values[4]
    except (OSError, ValueError, IndexError):
        return None
    return (busy, total) if total > 0 else None


def busy_now(seconds: float = SAMPLE_S) -> float | None:
    """Cores' worth of CPU that other processes use now, over `seconds` (this process's own
    use in that time subtracted), on the CPUs of this process's affinity; None where
    /proc/stat is not readable (not Linux)."""
    try:
        cpus = set(os.sched_getaffinity(0))
    except AttributeError:
        return None
    first, own = _cpu_times(cpus), time.process_time()
    if first is None:
        return None
    time.sleep(seconds)
    second, own = _cpu_times(cpus), time.process_time() - own
    if second is None or second[1] <= first[1]:
        return None
    fraction = (second[0] - first[0]) / (second[1] - first[1])
    return max(0.0, fraction * len(cpus) - own / seconds)


def busy_recent() -> float | None:
    """The 1-minute load average as cores' worth of this process's CPUs (its share where
    the affinity mask holds fewer CPUs than the machine); None where unknown. Only where
    /proc/stat is not readable: it counts this process's own threads too."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        return None
    return load * usable_cores() / (os.cpu_count() or usable_cores())


_TORCH_DEFAULT: list[int] = []


def torch_default() -> int:
    """torch's own thread count (one per physical core), as it was at the first call in this
    process: later calls are not changed by the torch.set_num_threads of an earlier run (a
    multirun's jobs share the process)."""
    if not _TORCH_DEFAULT:
        import torch

        _TORCH_DEFAULT.append(torch.get_num_threads())
    return _TORCH_DEFAULT[0]


@dataclass(frozen=True)
class ThreadChoice:
    """The torch thread count of a run and the reason, as one phrase for the log."""

    n: int
    reason: str


def free_threads(cores: int, busy: float, default: int) -> int:
    """The threads for `cores` usable CPUs of which `busy` cores' worth are used by other
    processes: the free cores, a core counting as taken when more than TAKEN of it is used
    (2 cores, 0.4 busy: 2; 1.0 busy: 1), at least 1, at most `default` (torch's)."""
    free = cores - busy
    return max(1, min(default, math.floor(free + (1 - TAKEN))))


def choose(requested: int | None, default: int, cores: int | None = None,
           busy: float | None = None) -> ThreadChoice:
    """The thread count for `threads=requested`: a positive int is taken as given; None
    (threads=null) takes free_threads over the usable cores and the other processes' use
    now (busy_now; the load average where /proc/stat is not readable). `cores` and `busy`
    are given by tests; else measured. default: torch's own count (torch_default)."""
    if requested:
        return ThreadChoice(int(requested), f"threads={requested}")
    cores = usable_cores() if cores is None else cores
    if busy is None:
        busy = busy_now()
        busy = busy_recent() if busy is None else busy
    if busy is None:
        return ThreadChoice(default, "threads=null: torch's default (machine load unknown)")
    n = free_threads(cores, busy, default)
    return ThreadChoice(n, f"threads=null: {cores} cores, {busy:.1f} of them used by other "
                           "processes")
