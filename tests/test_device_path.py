"""The GPU path without a GPU: the training step reads nothing back from the device.

On a GPU, bool(t), int(t), t.item() or t.tolist() on a device tensor waits for the device.
These tests mark every tensor that would live on the device with a tensor subclass
(`OnDevice`, propagated through every op), tell src.machine.hardware.on_host that such tensors are
not in host memory, and record each Python read of one during TS-Rep's step: there must be
none. Host-side work (planning length buckets on `host_lengths`, the CPU generator's
Bernoulli draw) stays on plain CPU tensors and is allowed.
"""

from __future__ import annotations

import functools
from types import SimpleNamespace

import pytest
import torch

from src.data.batch import SeriesBatch, pad_series
from src.losses.triplet import triplet_loss
from src.machine import hardware
from src.models.encoder import CausalCNNEncoder
from src.sampling.tsrep import TSRepSampler
from src.systems import finite_loss as checks
from src.systems.triplet import TripletSystem

READS = ("__bool__", "__int__", "__float__", "__index__", "item", "tolist", "numpy")


class OnDevice(torch.Tensor):
    """A tensor standing for one in GPU memory."""


@pytest.fixture
def device_reads(monkeypatch):
    """The list of device reads made while the fixture is active."""
    reads: list[str] = []
    monkeypatch.setattr(hardware, "on_host", lambda t: not isinstance(t, OnDevice))
    for name in READS:
        original = getattr(torch.Tensor, name)

        @functools.wraps(original)
        def counted(self, *args, _original=original, _name=name, **kwargs):
            if isinstance(self, OnDevice):
                reads.append(_name)
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(OnDevice, name, counted, raising=False)
    return reads


def _device(t: torch.Tensor) -> torch.Tensor:
    return t.as_subclass(OnDevice)


def _views(seed: int, lengths: list[int]):
    g = torch.Generator().manual_seed(seed)
    x, lens = pad_series([torch.randn(t, 3, generator=g) for t in lengths])
    batch = SeriesBatch(x, lens, torch.zeros(len(lengths), dtype=torch.long),
                        torch.arange(len(lengths)))
    views = TSRepSampler(0.3, 0.7)(batch, g)
    host = views.lengths.clone()
    views.x, views.lengths = _device(views.x), _device(views.lengths)
    views.source, views.start = _device(views.source), _device(views.start)
    views.batch = SeriesBatch(*(_device(t) for t in (batch.x, batch.lengths, batch.labels,
                                                     batch.index)))
    views.host_lengths = host  # what transfer_batch_to_device keeps on the host
    return views


@pytest.mark.parametrize("mode", ["online", "previous_epoch", "epoch"])
def test_tsrep_step_reads_nothing_back_from_the_device(device_reads, mode):
    torch.manual_seed(0)
    system = TripletSystem(CausalCNNEncoder(3, 8, 3, 16, 10, 3, 0.01), triplet_loss,
                           functools.partial(torch.optim.Adam, foreach=True), n_train=16,
                           nn_enabled=True, nn_p=1.0, nn_per_sample=False, nn_warmup_epochs=0,
                           bank_mode=mode, bank_chunk_size=4, bank_search="torch",
                           length_buckets=4, seed=0)
    for bank in (system.bank, system.staging):
        if bank is not None:
            bank.values = _device(torch.randn(16, 10))
            bank.filled = _device(torch.ones(16, dtype=torch.bool))
    lengths = [12, 40, 25, 60, 18, 33, 50, 22]  # very different lengths: several buckets
    for seed in range(3):
        views = _views(seed, lengths)
        loss, replaced = system.compute_loss(views)
        assert isinstance(loss, OnDevice) and isinstance(replaced, OnDevice)
        loss.backward()
    assert device_reads == []
    assert bool(replaced.all())  # p = 1: every positive replaced (read after the audit)


def test_the_audit_catches_a_device_read(device_reads):
    """The recording is real: one .item() on a device tensor is seen."""
    _device(torch.ones(2)).sum().item()
    assert device_reads == ["item"]


def _fake_system(step: int, every: int = 10):
    return SimpleNamespace(global_step=step - 1, current_epoch=0,
                           _trainer=SimpleNamespace(log_every_n_steps=every))


def test_finite_check_on_a_device_reads_only_at_logging_steps(device_reads):
    system = _fake_system(1)
    for step in range(1, 10):
        system.global_step = step - 1
        checks.require_finite(_device(torch.tensor(1.0)), system)
    assert device_reads == []  # steps 1-9: gathered on the device
    system.global_step = 9
    checks.require_finite(_device(torch.tensor(1.0)), system)
    assert device_reads == ["__bool__"]  # step 10: one read, when logging syncs anyway


def test_finite_check_on_a_device_names_the_steps_of_a_bad_loss(device_reads):
    system = _fake_system(1)
    with pytest.raises(FloatingPointError, match="steps 11-20"):
        for step in range(11, 21):
            system.global_step = step - 1
            loss = torch.tensor(float("nan") if step == 14 else 1.0)
            checks.require_finite(_device(loss), system)


def test_finite_check_on_the_cpu_stops_at_the_bad_step():
    system = _fake_system(7)
    with pytest.raises(FloatingPointError, match="at step 7"):
        checks.require_finite(torch.tensor(float("inf")), system)


def test_moving_views_to_a_device_keeps_their_lengths_on_the_host():
    """transfer_batch_to_device (here to the meta device, which needs no GPU) moves every
    tensor and keeps a CPU copy of the lengths for bucket planning."""
    torch.manual_seed(0)
    system = TripletSystem(CausalCNNEncoder(3, 8, 3, 16, 10, 3, 0.01), triplet_loss,
                           torch.optim.Adam, n_train=16, nn_enabled=True, nn_p=0.6,
                           nn_per_sample=False, nn_warmup_epochs=0, bank_mode="online",
                           bank_chunk_size=4, bank_search="torch", length_buckets=4, seed=0)
    g = torch.Generator().manual_seed(0)
    x, lens = pad_series([torch.randn(t, 3, generator=g) for t in (12, 40, 25, 60)])
    views = TSRepSampler(0.3, 0.7)(SeriesBatch(x, lens, torch.zeros(4, dtype=torch.long),
                                               torch.arange(4)), g)
    moved = system.transfer_batch_to_device(views, torch.device("meta"), 0)
    assert moved.x.device.type == "meta" and moved.batch.index.device.type == "meta"
    assert moved.host_lengths.device.type == "cpu"
    assert torch.equal(moved.host_lengths, views.lengths)
    same = system.transfer_batch_to_device(views, torch.device("cpu"), 0)
    assert same.host_lengths is None  # on the CPU the lengths are already on the host
