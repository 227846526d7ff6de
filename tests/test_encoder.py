"""The causal CNN: exact on padded batches, equal to the reference formulation."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from src.benchmarks.reference import reference_encode_each, reference_features
from src.data.batch import pad_series
from src.models.encoder import CausalCNNEncoder


def _paper_encoder(in_channels: int) -> CausalCNNEncoder:
    torch.manual_seed(1)
    return CausalCNNEncoder(in_channels, channels=40, depth=10, reduced_size=80, out_dim=100,
                            kernel_size=3, negative_slope=0.01)


def test_padded_batch_equals_each_series_alone():
    enc = _paper_encoder(6).eval()
    g = torch.Generator().manual_seed(0)
    series = [torch.randn(t, 6, generator=g) for t in (3, 57, 400, 1, 130)]
    x, lengths = pad_series(series)
    with torch.no_grad():
        batched = enc(x, lengths)
        alone = torch.cat([enc(s[None], torch.tensor([s.shape[0]])) for s in series])
    assert batched.shape == (5, 100)
    torch.testing.assert_close(batched, alone, rtol=1e-4, atol=1e-5)


def test_padding_values_do_not_matter():
    enc = _paper_encoder(3).eval()
    x, lengths = pad_series([torch.randn(20, 3), torch.randn(5, 3)])
    garbage = x.clone()
    garbage[1, 5:] = 1e3  # padding region of the short series
    with torch.no_grad():
        torch.testing.assert_close(enc(x, lengths), enc(garbage, lengths))


def test_fast_encoder_equals_reference_formulation_fixed_and_varying():
    enc = _paper_encoder(4).eval()
    g = torch.Generator().manual_seed(2)
    for lengths in ([100, 100, 100], [7, 29, 15, 400]):
        series = [torch.randn(t, 4, generator=g) for t in lengths]
        x, lens = pad_series(series)
        with torch.no_grad():
            fast = enc(x, lens)
            ref = reference_encode_each(enc, series).float()
        torch.testing.assert_close(fast, ref, rtol=1e-4, atol=1e-4)


def test_one_by_one_collapse_is_exact():
    """Series shorter than the largest dilations take the 1x1 path; features still match."""
    enc = _paper_encoder(2).eval()
    x = torch.randn(2, 10, 2)  # dilations 16..1024 collapse
    with torch.no_grad():
        fast = enc.features(x)
        ref = reference_features(enc, x).float()
    torch.testing.assert_close(fast, ref, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("length", [1, 2, 3, 4, 5, 8, 9, 16, 17])
def test_dead_taps_are_dropped_exactly(length):
    """k = 3, dilation 4: at T <= 4 one tap is live (1x1), at 5 <= T <= 8 two, from T = 9 all
    three. The trimmed convolution equals the full causal one (left pad 8) in values and in
    the gradients of the weight-norm parameters (the dropped taps still get theirs through
    the norm)."""
    from src.models.encoder import CausalConv1d, live_taps

    assert [live_taps(3, 4, t) for t in (1, 4, 5, 8, 9, 100)] == [1, 1, 2, 2, 3, 3]
    torch.manual_seed(0)
    conv = CausalConv1d(3, 5, 3, dilation=4)
    x = torch.randn(2, 3, length)
    outs, grads = [], []
    for forward in (conv, lambda v: F.conv1d(F.pad(v, (8, 0)), conv.conv.weight,
                                             conv.conv.bias, dilation=4)):
        conv.zero_grad()
        out = forward(x)
        (out * torch.linspace(-1, 1, length)).sum().backward()
        outs.append(out.detach())
        grads.append([p.grad.clone() for p in conv.parameters()])
    torch.testing.assert_close(outs[0], outs[1], rtol=0, atol=1e-6)
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_causality_output_never_sees_the_future(small_encoder):
    x = torch.randn(1, 30, 3)
    y = x.clone()
    y[0, 20:] = torch.randn(10, 3)
    with torch.no_grad():
        fx, fy = small_encoder.features(x), small_encoder.features(y)
    torch.testing.assert_close(fx[..., :20], fy[..., :20])
    assert not torch.allclose(fx[..., 20:], fy[..., 20:])


def test_per_timestep_last_step_equals_instance_representation(small_encoder):
    x = torch.randn(2, 25, 3)
    with torch.no_grad():
        per_step = small_encoder.per_timestep(x)
        inst = small_encoder(x, torch.tensor([25, 25]))
        prefix = small_encoder(x[:, :10], torch.tensor([10, 10]))
    assert per_step.shape == (2, 25, 5)
    torch.testing.assert_close(per_step[:, -1], inst)
    torch.testing.assert_close(per_step[:, 9], prefix)


def test_wrong_channel_count_is_a_clear_error(small_encoder):
    import pytest

    with pytest.raises(ValueError, match=r"expects input \(B, T, 3\)"):
        small_encoder(torch.randn(2, 10, 4), torch.tensor([10, 10]))


def test_length_buckets_give_the_same_representations_and_gradients():
    from src.models.buckets import encode_bucketed, plan_buckets

    enc = _paper_encoder(3)
    g = torch.Generator().manual_seed(4)
    lengths = torch.randint(5, 300, (40,), generator=g)
    x, lens = pad_series([torch.randn(int(t), 3, generator=g) for t in lengths])
    buckets = plan_buckets(lens, 4)
    assert len(buckets) > 1 and sorted(torch.cat(buckets).tolist()) == list(range(40))
    one = enc(x, lens)
    grad_one = torch.autograd.grad(one.square().sum(), list(enc.parameters()))
    many = encode_bucketed(enc, x, lens, 4)
    grad_many = torch.autograd.grad(many.square().sum(), list(enc.parameters()))
    torch.testing.assert_close(many, one, rtol=1e-4, atol=1e-5)
    for a, b in zip(grad_many, grad_one, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4)


def test_channels_last_layout_equals_conv1d_layout_values_and_gradients(small_encoder):
    """features() runs (1, k) conv2d on channels-last (B, C, 1, T); the same modules on plain
    (B, C, T) run conv1d (export's path). Same values and weight gradients, including the
    1x1-collapsed layers (T = 5 < dilation 8)."""
    torch.manual_seed(1)
    for t in (40, 5):
        x = torch.randn(3, t, 3)
        fast = small_encoder.features(x)
        plain = small_encoder.network(x.transpose(1, 2).contiguous())
        assert fast.shape == plain.shape == (3, 12, t)
        torch.testing.assert_close(fast, plain, rtol=1e-5, atol=1e-6)
        grads = []
        for out in (small_encoder.features(x), small_encoder.network(x.transpose(1, 2))):
            small_encoder.zero_grad()
            (out * torch.linspace(-1, 1, t)).sum().backward()
            grads.append([p.grad.clone() for p in small_encoder.parameters() if p.grad is not None])
        for a, b in zip(*grads, strict=True):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)




def test_in_place_leaky_relu_changes_no_loss_bit(monkeypatch):
    """python -m src.bench --ab leaky=copy,inplace: after 5 Adam steps on the same views the
    losses are bit-identical, so the in-place LeakyReLU gives the same gradients too."""
    import src.models.encoder as E
    from src.benchmarks.ab import ab

    inplace = E.CausalBlock.forward
    monkeypatch.setattr(E.CausalBlock, "forward", inplace)  # restored after the test
    out = ab("japanesevowels", "leaky", ["copy", "inplace"], steps=5, wall=False)
    assert out["max_rel_loss_diff"] == 0.0 and out["copy_ms"] > 0 and out["inplace_ms"] > 0
    assert E.CausalBlock.forward is not inplace  # "copy" (the first variant) is restored




# ------------------------------------------------------------ time chunks (issue 31)


def _chunk_pair(chunk_steps: int) -> tuple[CausalCNNEncoder, CausalCNNEncoder]:
    """A narrow encoder of depth 8 (its last block's dilation 256: contexts of 512 steps,
    longer than a chunk of 256-300 steps) twice, the same random weights: one pass, and time
    chunks of chunk_steps row-steps."""
    pair = []
    for chunk in (None, chunk_steps):
        torch.manual_seed(1)
        pair.append(CausalCNNEncoder(3, channels=8, depth=8, reduced_size=8, out_dim=4,
                                     kernel_size=3, negative_slope=0.01, chunk_steps=chunk))
    return pair[0], pair[1]


@pytest.mark.parametrize("lengths", [[900], [1000], [2700, 40, 1300, 900], [3, 1]])
def test_chunked_encoding_equals_one_pass(lengths):
    """Chunk length 300 for one row: 900 is a multiple of it, 1000 is not; in the batch the
    short rows leave the later chunks; [3, 1] is below chunk_steps (the one-pass path)."""
    one, chunked = _chunk_pair(300)
    g = torch.Generator().manual_seed(3)
    x, lens = pad_series([torch.randn(t, 3, generator=g) for t in lengths])
    assert chunked.chunked(x) == (x.shape[0] * x.shape[1] > 300)
    with torch.no_grad():
        torch.testing.assert_close(chunked(x, lens), one(x, lens), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(chunked.per_timestep(x), one.per_timestep(x),
                                   rtol=1e-5, atol=1e-6)


def test_chunked_training_gives_the_one_pass_gradients():
    one, chunked = _chunk_pair(256)
    g = torch.Generator().manual_seed(4)
    x, lens = pad_series([torch.randn(t, 3, generator=g) for t in (900, 400, 64)])
    for enc in (one, chunked):
        enc.zero_grad()
        enc(x, lens).square().sum().backward()
    for (name, p), q in zip(one.named_parameters(), chunked.parameters(), strict=True):
        scale = float(p.grad.abs().max())  # float32 rounding, relative to the tensor's scale
        assert scale > 0 and float((q.grad - p.grad).abs().max()) <= 1e-5 * scale, name


def _saved_mib(enc: CausalCNNEncoder, t: int) -> float:
    """MiB of the tensors autograd saves for backward in one forward of a (1, t, 3) input."""
    from src.systems.memory_budget import _saved_bytes

    return _saved_bytes(enc, t, 3) / 2**20


def test_chunked_training_memory_does_not_grow_with_the_series():
    """What a training forward holds for backward: one pass grows with t (all activations),
    chunks hold only each chunk's input and carried contexts (~the context per chunk)."""
    one, chunked = _chunk_pair(4096)
    small, large = 8192, 32768
    grow_one = _saved_mib(one, large) - _saved_mib(one, small)
    grow_chunked = _saved_mib(chunked, large) - _saved_mib(chunked, small)
    from src.systems.memory_budget import context_bytes_per_row

    per_chunk = (context_bytes_per_row(chunked) + 4096 * 3 * 4) / 2**20
    assert grow_one > 20  # ~1 KiB per step: 24576 more steps
    assert grow_chunked <= (large - small) / 4096 * per_chunk * 1.1
    assert grow_chunked < grow_one / 20


def test_chunk_steps_must_be_positive():
    with pytest.raises(ValueError, match="chunk_steps must be >= 1 or null; got 0"):
        CausalCNNEncoder(2, 4, 2, 4, 3, 3, 0.01, chunk_steps=0)
