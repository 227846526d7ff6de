"""What the machine can do: the CPU and its instruction sets, the libraries torch runs on,
and the training precision `trainer.precision=auto` picks from them.

A speed figure means little without the CPU it was measured on (the same step is 3x faster
on an AVX-512 + AMX machine than on an AVX2 one, and bf16 is 1.5x faster there but 4-11x
slower on AVX2: docs/performance.md), so src.benchmarks.step prints `cpu_info()` and every run's
environment.json keeps it.
"""

from __future__ import annotations

import os
import platform
import re
from functools import lru_cache

import torch

# The CPU flags (Linux /proc/cpuinfo names) that decide the speed of our kernels.
ISA_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")

AUTO = "auto"
AUTO_BF16 = "auto-bf16"
FP32 = "32-true"
BF16 = "bf16-mixed"


@lru_cache(maxsize=4)
def _cpuinfo(field: str) -> str | None:
    """The first value of `field` in /proc/cpuinfo (None where it is not readable: not Linux)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith(field):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags (empty where /proc/cpuinfo is not readable: not Linux)."""
    return frozenset((_cpuinfo("flags") or "").split())


def cpu_model() -> str:
    """The CPU's model name ("AMD EPYC", "Intel(R) Xeon(R) Platinum 8480C", ...)."""
    return _cpuinfo("model name") or platform.processor() or platform.machine()


def _library_versions() -> dict[str, str | None]:
    config = torch.__config__.show()
    onednn = re.search(r"MKL-DNN v([\w.]+)", config)
    mkl = re.search(r"Math Kernel Library Version ([\w.]+)", config)
    return {"onednn": onednn.group(1) if onednn else None, "mkl": mkl.group(1) if mkl else None}


def cpu_info() -> dict[str, object]:
    """The CPU (model, logical cores, the ISA_FLAGS it has), torch's CPU kernel level
    (torch.backends.cpu.get_cpu_capability: "AVX2", "AVX512", ...), the oneDNN and MKL
    versions torch was built with, torch's thread count, and the GPU if torch sees one."""
    flags = cpu_flags()
    info: dict[str, object] = {
        "cpu": cpu_model(), "cpu_count": os.cpu_count(),
        "isa": [f for f in ISA_FLAGS if f in flags],
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        **_library_versions(), "torch_threads": torch.get_num_threads(),
    }
    if torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(0)
    return info


def on_host(t: torch.Tensor) -> bool:
    """Whether reading t's values in Python (bool(), int(), .item()) is free: t is in host
    memory. On a GPU such a read waits for the device: the training step avoids them."""
    return t.device.type == "cpu"


def uses_gpu(accelerator: str | None) -> bool:
    """Whether a Trainer with this `trainer.accelerator` trains on a CUDA GPU."""
    accelerator = (accelerator or "auto").lower()
    if accelerator in ("gpu", "cuda"):
        return True
    return accelerator == "auto" and torch.cuda.is_available()


def native_bf16(gpu: bool) -> bool:
    """Whether bf16 matrix arithmetic runs in hardware: a bf16-capable CUDA GPU (Ampere or
    newer), or a CPU with AMX-BF16 (Sapphire Rapids and newer). AVX-512-BF16 alone is not
    counted: oneDNN's bf16 convolutions were not measured faster there."""
    if gpu:
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return "amx_bf16" in cpu_flags()


def resolve_precision(precision: str | int, accelerator: str | None) -> str:
    """`trainer.precision` as Lightning takes it: "auto" (the default) is "32-true";
    "auto-bf16" becomes "bf16-mixed" where the training device has native bf16 (native_bf16),
    else "32-true"; any other value is returned as given (as a string).

    Why "auto" is not bf16 on native-bf16 hardware: with bf16 autocast, JapaneseVowels' NMI
    over 5 seeds was 0.937 ± 0.015 against 0.952 ± 0.013 in float32, 1.1 float32 standard
    deviations lower (results/precision; BasicMotions and every SVM accuracy were within
    one), so bf16 is the user's choice, not a silent default (docs/performance.md "Flags")."""
    if str(precision) == AUTO:
        return FP32
    if str(precision) == AUTO_BF16:
        return BF16 if native_bf16(uses_gpu(accelerator)) else FP32
    return str(precision)
