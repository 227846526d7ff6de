"""The machine description and trainer.precision=auto / auto-bf16, with the hardware mocked."""

from __future__ import annotations

import pytest
import torch

from src.machine import hardware
from src.run.build import fit
from tests.conftest import compose_cfg


@pytest.fixture
def cpu(monkeypatch):
    """Set the CPU flags and GPU that src.machine.hardware sees."""
    def set_(flags=(), cuda=False, cuda_bf16=False):
        monkeypatch.setattr(hardware, "cpu_flags", lambda: frozenset(flags))
        monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
        monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: cuda_bf16)
    return set_


@pytest.mark.parametrize("flags,cuda,cuda_bf16,accelerator,expected", [
    (("avx2", "fma"), False, False, "auto", "32-true"),              # the development machine
    (("avx2", "avx512f", "avx512_bf16"), False, False, "auto", "32-true"),  # no AMX
    (("avx2", "avx512f", "amx_bf16", "amx_tile"), False, False, "auto", "bf16-mixed"),
    (("avx2", "amx_bf16"), False, False, "cpu", "bf16-mixed"),
    (("avx2",), True, True, "auto", "bf16-mixed"),                   # Ampere+ GPU
    (("avx2",), True, False, "gpu", "32-true"),                      # Pascal / Volta GPU
    (("avx2",), True, True, "cpu", "32-true"),                       # GPU present, CPU asked
    (("amx_bf16",), True, False, "auto", "32-true"),                 # trains on the GPU
])
def test_auto_bf16_precision_follows_the_training_device(cpu, flags, cuda, cuda_bf16,
                                                         accelerator, expected):
    cpu(flags, cuda, cuda_bf16)
    assert hardware.resolve_precision("auto-bf16", accelerator) == expected
    # the default, auto, is float32 on every device (the JapaneseVowels measurement)
    assert hardware.resolve_precision("auto", accelerator) == "32-true"


@pytest.mark.parametrize("given", ["32-true", "bf16-mixed", "64-true", 32])
def test_explicit_precision_is_kept(cpu, given):
    cpu(("amx_bf16",))
    assert hardware.resolve_precision(given, "auto") == str(given)


def test_fit_passes_the_resolved_precision_to_the_trainer(cpu, monkeypatch):
    """trainer.precision=auto-bf16 reaches Lightning as bf16-mixed on a mocked AMX CPU, and
    the default (auto) as 32-true there."""
    import src.run.build as build

    seen = {}

    class Stop(Exception):
        pass

    def fake_instantiate(node, **kwargs):
        seen.update(kwargs)
        raise Stop

    monkeypatch.setattr(build, "instantiate", fake_instantiate)
    cfg = compose_cfg([])
    assert cfg.trainer.precision == "auto"
    bf16 = compose_cfg(["trainer.precision=auto-bf16"])
    for config, flags, expected in ((bf16, ("amx_bf16",), "bf16-mixed"),
                                    (bf16, ("avx2",), "32-true"),
                                    (cfg, ("amx_bf16",), "32-true")):
        cpu(flags)
        with pytest.raises(Stop):
            fit(config, None, None, [], None, "/tmp")
        assert seen["precision"] == expected


def test_cpu_info_names_the_cpu_its_isa_and_libraries():
    info = hardware.cpu_info()
    assert isinstance(info["cpu"], str) and info["cpu"]
    assert set(info["isa"]) <= set(hardware.ISA_FLAGS)
    assert info["torch_cpu_capability"] in ("DEFAULT", "AVX2", "AVX512", "ZVECTOR", "VSX",
                                            "SVE256", "SVE128", "NEON")
    assert info["onednn"] and info["onednn"][0].isdigit()  # the CPU build has oneDNN
    assert info["torch_threads"] == torch.get_num_threads()
