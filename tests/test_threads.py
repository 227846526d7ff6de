"""The thread choice of `threads=null` (src.machine.threads) on mocked load and affinity, the OpenMP
wait policy set before torch loads, and the early speed line of training."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from src.machine import threads
from tests.conftest import REPO


@pytest.mark.parametrize("cores, busy, default, expected", [
    (2, 0.0, 2, 2),    # idle: every core
    (2, 0.4, 2, 2),    # a core less than half used by others still counts as free
    (2, 0.6, 2, 1),    # more than half: taken
    (2, 1.0, 2, 1),    # one process spinning on one core (issue 32): 1 thread
    (2, 3.5, 2, 1),    # oversubscribed: never fewer than 1
    (16, 4.0, 16, 12),
    (16, 0.0, 8, 8),   # never more than torch's default (physical cores)
    (1, 0.0, 1, 1),
])
def test_free_threads_takes_the_cores_other_processes_leave(cores, busy, default, expected):
    assert threads.free_threads(cores, busy, default) == expected


def test_choose_keeps_a_given_count_and_measures_only_for_null(monkeypatch):
    def fail() -> float:
        raise AssertionError("measured for an explicit thread count")

    monkeypatch.setattr(threads, "busy_now", fail)
    assert threads.choose(3, default=2) == threads.ThreadChoice(3, "threads=3")
    monkeypatch.setattr(threads, "busy_now", lambda: 1.0)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    choice = threads.choose(None, default=2)
    assert choice.n == 1 and choice.reason == ("threads=null: 2 cores, 1.0 of them used by "
                                               "other processes")
    monkeypatch.setattr(threads, "busy_now", lambda: 0.1)
    assert threads.choose(None, default=2).n == 2
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {3})  # taskset -c 3
    assert threads.choose(None, default=2).n == 1


def test_choose_falls_back_to_the_load_average_then_to_torchs_default(monkeypatch):
    monkeypatch.setattr(threads, "busy_now", lambda: None)  # no /proc/stat (macOS)
    monkeypatch.setattr(threads, "usable_cores", lambda: 4)
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    monkeypatch.setattr(os, "getloadavg", lambda: (6.0, 0.0, 0.0))
    # 6 busy of the machine's 8 cores is 3 of this process's 4
    assert threads.busy_recent() == 3.0
    assert threads.choose(None, default=4).n == 1

    def no_load():
        raise OSError

    monkeypatch.setattr(os, "getloadavg", no_load)
    choice = threads.choose(None, default=4)
    assert choice.n == 4 and "machine load unknown" in choice.reason


def test_busy_now_counts_the_other_processes_cpu_on_this_process_cpus(monkeypatch):
    samples = iter([(1000.0, 4000.0), (1300.0, 4400.0)])  # (busy, total) jiffies on 2 CPUs
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(threads, "_cpu_times", lambda cpus: next(samples))
    monkeypatch.setattr(threads.time, "sleep", lambda s: None)
    clock = iter([10.0, 10.1])  # this process used 0.1 s of CPU in the 1 s window
    monkeypatch.setattr(threads.time, "process_time", lambda: next(clock))
    # 300 of 400 jiffies busy over 2 CPUs = 1.5 cores, minus this process's 0.1
    assert threads.busy_now(1.0) == pytest.approx(1.4)


def test_cpu_times_reads_only_the_named_cpus(tmp_path, monkeypatch):
    stat = ("cpu  9 9 9 9 9 9 9 9 0 0\n"
            "cpu0 10 0 5 80 5 0 0 0 0 0\n"
            "cpu1 50 0 0 50 0 0 0 0 0 0\n"
            "intr 1 2 3\n")
    real_open = open

    def fake_open(path, *args, **kwargs):
        if path == "/proc/stat":
            path = tmp_path / "stat"
            path.write_text(stat)
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr("builtins.open", fake_open)
    assert threads._cpu_times({0}) == (15.0, 100.0)  # idle and iowait are not busy
    assert threads._cpu_times({0, 1}) == (65.0, 200.0)
    assert threads._cpu_times({5}) is None


def test_wait_policy_is_passive_unless_the_user_chose_one():
    env: dict[str, str] = {}
    assert threads.set_wait_policy(env) and env == {"OMP_WAIT_POLICY": "passive"}
    for given in ({"OMP_WAIT_POLICY": "active"}, {"GOMP_SPINCOUNT": "10000"}):
        env = dict(given)
        assert not threads.set_wait_policy(env) and env == given


def test_importing_the_package_sets_the_policy_before_torch_loads_libgomp():
    """`python -m src.<tool>` imports src/__init__.py first; the policy is in the
    environment before torch is imported, which is when libgomp reads it."""
    env = {k: v for k, v in os.environ.items() if k not in threads.WAIT_VARS}
    code = ("import sys, os, src; assert 'torch' not in sys.modules; "
            "print(os.environ.get('OMP_WAIT_POLICY'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                         text=True, check=True, timeout=120)
    assert out.stdout.strip() == "passive"
    env["OMP_WAIT_POLICY"] = "active"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                         text=True, check=True, timeout=120)
    assert out.stdout.strip() == "active"


def test_torch_default_is_the_first_count_seen(monkeypatch):
    monkeypatch.setattr(threads, "_TORCH_DEFAULT", [2])
    import torch

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)  # an earlier run of the same process
        assert threads.torch_default() == 2
    finally:
        torch.set_num_threads(before)


def test_resume_with_threads_null_keeps_the_runs_first_count(tmp_path, monkeypatch):
    """A different thread count changes the float results (measured: 170 BasicMotions steps
    at 1 and 2 threads end with different weights), so a resume keeps the first count."""
    import json

    from omegaconf import OmegaConf

    from src.train import _thread_choice

    monkeypatch.setattr(threads, "busy_now", lambda: 2.0)  # the machine is busy now
    (tmp_path / "environment.json").write_text(json.dumps({"machine": {"torch_threads": 2}}))
    resume = OmegaConf.create({"resume": True, "threads": None})
    choice = _thread_choice(resume, tmp_path)
    assert choice.n == 2 and "on resume: the run's first count" in choice.reason
    resume.threads = 1  # threads=1 on the resume command line
    assert _thread_choice(resume, tmp_path).n == 1
    fresh = OmegaConf.create({"resume": False, "threads": None})
    assert _thread_choice(fresh, tmp_path).n == 1  # a fresh run measures
    (tmp_path / "environment.json").write_text("{}")  # a run from before: measured too
    assert _thread_choice(resume, tmp_path).n == 1
