"""The nearest-neighbour bank and the NN positive of the triplet system."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from src.losses.triplet import triplet_loss
from src.models.bank import SEARCHES, NNBank
from src.systems.triplet import TripletSystem
from tests.conftest import REPO


def _bank(values: list[list[float]], chunk: int = 1024, search: str = "torch") -> NNBank:
    bank = NNBank(len(values), len(values[0]), chunk, search)
    bank.replace_all(torch.tensor(values))
    return bank


@pytest.mark.parametrize("search", SEARCHES)
def test_nearest_excludes_self_and_the_batch(search):
    bank = _bank([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [5.0, 5.0], [1.0, 0.0]], search=search)
    q = torch.tensor([[0.0, 0.0]])
    assert bank.nearest(q, exclude=torch.tensor([0])).item() == 1
    assert bank.nearest(q, exclude=torch.tensor([0, 1, 2])).item() == 4


@pytest.mark.parametrize("search", SEARCHES)
def test_nearest_uses_l1_not_l2(search):
    # From the origin: (1, 1) is nearer in L2 (1.41 < 1.9), (1.9, 0) nearer in L1 (1.9 < 2).
    bank = _bank([[1.0, 1.0], [1.9, 0.0]], search=search)
    assert bank.nearest(torch.zeros(1, 2), exclude=torch.tensor([], dtype=torch.long)).item() == 1


def test_chunked_search_equals_one_block_and_brute_force():
    g = torch.Generator().manual_seed(0)
    values = torch.randn(1000, 16, generator=g)
    q = torch.randn(7, 16, generator=g)
    exclude = torch.tensor([3, 10, 999])
    small, big = NNBank(1000, 16, 37, "torch"), NNBank(1000, 16, 4096, "torch")
    small.replace_all(values)
    big.replace_all(values)
    d = torch.cdist(q, values, p=1)
    d[:, exclude] = float("inf")
    assert torch.equal(small.nearest(q, exclude), d.argmin(1))
    assert torch.equal(big.nearest(q, exclude), d.argmin(1))


def test_faiss_search_equals_brute_force_with_excluded_rows():
    g = torch.Generator().manual_seed(1)
    values = torch.randn(3000, 20, generator=g)
    q = values[:64] + 0.01 * torch.randn(64, 20, generator=g)  # each query's twin is excluded
    exclude = torch.arange(64)
    bank = NNBank(3000, 20, 512, "faiss")
    bank.replace_all(values)
    d = torch.cdist(q, values, p=1)
    d[:, exclude] = float("inf")
    assert torch.equal(bank.nearest(q, exclude), d.argmin(1))
    assert torch.equal(bank._nearest_faiss(q, exclude), d.argmin(1))  # the path it took
    # every row excluded: no neighbour
    assert bank.nearest(q[:2], torch.arange(3000)).tolist() == [-1, -1]


def test_unfilled_rows_and_empty_banks_give_no_neighbour():
    bank = NNBank(4, 2, 16, "faiss")
    bank.update(torch.tensor([2]), torch.tensor([[3.0, 3.0]]))
    q = torch.zeros(2, 2)
    assert bank.nearest(q, exclude=torch.tensor([0])).tolist() == [2, 2]
    assert bank.nearest(q, exclude=torch.tensor([2])).tolist() == [-1, -1]


def _system(p: float, per_sample: bool = False, n_train: int = 6, search: str = "torch"
            ) -> TripletSystem:
    from src.models.encoder import CausalCNNEncoder

    enc = CausalCNNEncoder(2, 4, 2, 4, 3, 3, 0.01)
    return TripletSystem(enc, triplet_loss, lambda params: torch.optim.Adam(params), n_train,
                         nn_enabled=True, nn_p=p, nn_per_sample=per_sample, nn_warmup_epochs=0,
                         bank_mode="epoch", bank_chunk_size=8, bank_search=search,
                         length_buckets=1,
                         seed=0)


@pytest.mark.parametrize("search", SEARCHES)
def test_replacement_is_detached_and_from_the_bank(search):
    system = _system(p=1.0, search=search)
    system.bank.replace_all(torch.arange(18, dtype=torch.float32).reshape(6, 3))
    z_pos = torch.zeros(2, 3, requires_grad=True)
    new, picked = system.nearest_positive(z_pos, index=torch.tensor([0, 1]))
    assert picked.all()
    assert torch.equal(new, system.bank.values[[2, 2]])  # nearest to 0 not in {0, 1}
    new.sum().backward()
    assert torch.equal(z_pos.grad, torch.zeros(2, 3))  # nothing flows through the replacement
    z_keep = torch.zeros(2, 3, requires_grad=True)
    kept, picked = _system(p=0.0).nearest_positive(z_keep, index=torch.tensor([0, 1]))
    kept.sum().backward()
    assert not picked.any() and torch.equal(z_keep.grad, torch.ones(2, 3))


def test_bernoulli_per_batch_vs_per_sample(monkeypatch):
    # The draws are keyed by the global step: emulate a trainer stepping.
    step = iter(range(10**6))
    monkeypatch.setattr(TripletSystem, "global_step", property(lambda self: next(step)))
    per_batch, per_sample = _system(0.5), _system(0.5, per_sample=True, n_train=40)
    per_batch.bank.replace_all(torch.randn(6, 3))
    per_sample.bank.replace_all(torch.randn(40, 3))
    mixed_batches = 0
    fractions = []
    for _ in range(200):
        _, pb = per_batch.nearest_positive(torch.randn(4, 3), torch.arange(4))
        assert pb.all() or not pb.any()  # one draw for the whole batch
        _, ps = per_sample.nearest_positive(torch.randn(8, 3), torch.arange(8))
        mixed_batches += bool(ps.any() and not ps.all())
        fractions.append(pb.float().mean().item())
    assert mixed_batches > 100
    assert 0.4 < sum(fractions) / len(fractions) < 0.6


def test_benchmark_bank_line_times_both_searches_and_they_agree():
    from src.benchmarks.step import bench_bank

    out = bench_bank([2000], queries=8, dim=10, reps=1)
    assert out["bank_same_result_n2000"] is True
    assert out["bank_search_s_n2000"] > 0 and out["bank_search_torch_s_n2000"] > 0


def test_faiss_loader_fallbacks_are_not_logged_at_info():
    """Hydra logs at INFO: faiss's loader must not print its SIMD-fallback ModuleNotFoundErrors."""
    code = ("import logging; logging.basicConfig(level=logging.INFO); "
            "from src.models.bank import NNBank; NNBank(4, 2, 2, 'faiss')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, check=True)
    assert "faiss.loader" not in out.stderr, out.stderr
