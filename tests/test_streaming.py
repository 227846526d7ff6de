"""The streaming encoder is exact: row t of push equals encode([x], per_timestep=True) row t
(tolerance: |stream - offline| <= 1e-6 + 1e-5 |offline|, float32 rounding) for chunk sizes 1,
7, 64 and random mixes, TS-Rep and T-Loss encoders, random weights and a trained run; the
windowed output equals the offline windowed max of the features; the step modules
(TorchScript, ONNX) equal the Python stream."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from src.api import TSRep, _build_encoder
from src.models.streaming import BUFFER_STEPS, StreamingEncoder

pytestmark = pytest.mark.usefixtures("one_thread")

RTOL, ATOL = 1e-5, 1e-6
CHUNKINGS = {"1": [1], "7": [7], "64": [64], "mix": None}


def _fitted(model: str, channels: int = 3, depth: int = 2, seed: int = 0) -> TSRep:
    """A TSRep of `model` (tsrep or tloss: its real config and encoder builder) with random
    weights (weight-norm magnitudes g != |v|) and made-up standardisation statistics."""
    est = TSRep(model=model, channels=8, depth=depth, reduced_size=12, out_dim=5)
    cfg = est.config()
    from omegaconf import OmegaConf

    mc = OmegaConf.to_container(cfg.model, resolve=True)
    torch.manual_seed(seed)
    enc = _build_encoder(mc, channels, None)
    with torch.no_grad():
        for name, p in enc.named_parameters():
            if name.endswith("original0"):
                p.mul_(torch.rand_like(p) + 0.5)
    rng = np.random.default_rng(seed)
    return est._set_fitted({"encoder": enc.state_dict(), "model_config": mc,
                            "mean": torch.from_numpy(rng.normal(size=channels)),
                            "std": torch.from_numpy(rng.uniform(0.5, 2.0, size=channels)),
                            "n_channels": channels, "eval_batch_size": 16})


def _chunks(n: int, sizes: list[int] | None, seed: int = 0) -> list[slice]:
    rng = np.random.default_rng(seed)
    out, i, k = [], 0, 0
    while i < n:
        m = sizes[k % len(sizes)] if sizes else int(rng.choice([1, 2, 7, 64, 300, 3]))
        out.append(slice(i, min(i + m, n)))
        i += m
        k += 1
    return out


def _push_all(stream: StreamingEncoder, x: np.ndarray, sizes: list[int] | None) -> np.ndarray:
    return np.concatenate([stream.push(x[s]) for s in _chunks(len(x), sizes)])


def _series(t: int, c: int = 3, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(t, c)) * 2.0 + 1.0).astype(np.float32)


@pytest.mark.parametrize("model", ["tsrep", "tloss"])
@pytest.mark.parametrize("chunking", list(CHUNKINGS))
def test_stream_equals_per_timestep_encode(model, chunking):
    est = _fitted(model)
    x = _series(700)  # > BUFFER_STEPS: the buffers shift back several times
    ref = est.encode([x], per_timestep=True)[0]
    got = _push_all(est.stream(), x, CHUNKINGS[chunking])
    assert got.shape == ref.shape == (700, 5) and got.dtype == np.float32
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
    # and row t is the instance representation of the series cut at t
    for t in (0, 28, 299, 699):
        np.testing.assert_allclose(got[t], est.encode([x[:t + 1]])[0], rtol=RTOL, atol=ATOL)


def test_stream_spans_longer_than_the_buffer():
    """depth 8: dilations up to 256, spans 512 > BUFFER_STEPS, receptive field 2045."""
    est = _fitted("tsrep", channels=2, depth=8)
    stream = est.stream()
    assert max(c.span for convs, _, _ in stream.blocks for c in convs) > BUFFER_STEPS
    assert stream.receptive_field == 1 + 2 * 2 * (2 ** 9 - 1)
    x = _series(2600, c=2)
    ref = est.encode([x], per_timestep=True)[0]
    np.testing.assert_allclose(_push_all(stream, x, None), ref, rtol=RTOL, atol=ATOL)


def test_stream_of_a_trained_run(trained_run):
    est = TSRep.from_run(trained_run)
    x = _series(450, c=est.n_channels_in_, seed=3)
    ref = est.encode([x], per_timestep=True)[0]
    for sizes in ([1], [7], [64], None):
        stream = TSRep.from_run(trained_run).stream()
        np.testing.assert_allclose(_push_all(stream, x, sizes), ref, rtol=RTOL, atol=ATOL)


def _windowed_offline(est: TSRep, x: np.ndarray, w: int) -> np.ndarray:
    """Linear(max over (t - W, t] of the offline features, computed on the whole series)."""
    xs = ((x.astype(np.float64) - est.mean_) / est.std_).astype(np.float32)
    with torch.no_grad():
        h = est.encoder_.features(torch.from_numpy(xs)[None])[0]  # (R, T)
        win = torch.stack([h[:, max(0, t - w + 1):t + 1].amax(1) for t in range(h.shape[1])])
        return est.encoder_.linear(win).numpy()


@pytest.mark.parametrize("w", [1, 5, 50, 300])
@pytest.mark.parametrize("chunking", list(CHUNKINGS))
def test_window_equals_the_offline_windowed_max(w, chunking):
    est = _fitted("tsrep")
    x = _series(800)
    ref = _windowed_offline(est, x, w)
    got = _push_all(est.stream(window=w), x, CHUNKINGS[chunking])
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
    full = est.encode([x], per_timestep=True)[0]
    np.testing.assert_allclose(got[:w], full[:w], rtol=RTOL, atol=ATOL)  # t < W: the same
    if w < 300:  # a short window forgets: it differs from the running max later on
        assert np.abs(got[w + 100:] - full[w + 100:]).max() > 1e-3


def test_window_versus_encoding_the_cropped_window():
    """The documented difference: the cropped window's features equal the stream's from its
    (R - 1)-th step on (R the receptive field) and differ before (zero left context)."""
    est = _fitted("tsrep")
    r = est.stream().receptive_field
    assert r == 1 + 2 * 2 * (2 ** 3 - 1)  # depth 2 + the reduction block, k = 3
    x = _series(400)
    xs = torch.from_numpy(((x - est.mean_) / est.std_).astype(np.float32))[None]
    start = 200
    with torch.no_grad():
        full = est.encoder_.features(xs)[0, :, start:]
        crop = est.encoder_.features(xs[:, start:])[0]
    torch.testing.assert_close(crop[:, r - 1:], full[:, r - 1:], rtol=RTOL, atol=ATOL)
    assert (crop[:, :r - 1] - full[:, :r - 1]).abs().max() > 1e-3


def test_reset_starts_a_new_series_and_state_is_fixed():
    est = _fitted("tsrep")
    for w in (None, 40):
        stream = est.stream(window=w)
        size = stream.state_bytes
        _push_all(stream, _series(1000, seed=5), None)
        assert stream.state_bytes == size  # independent of how long the stream ran
        stream.reset()
        y = _series(120, seed=6)
        np.testing.assert_allclose(_push_all(stream, y, [7]),
                                   _push_all(est.stream(window=w), y, [7]), rtol=0, atol=0)
    stream = est.stream()
    spans = [(c.span, c.buffer.shape[1]) for convs, _, _ in stream.blocks for c in convs]
    assert stream.state_bytes == 4 * (sum((s + BUFFER_STEPS) * cin for s, cin in spans) + 12)


def test_push_refuses_bad_samples_and_keeps_its_state():
    est = _fitted("tsrep")
    x = _series(50)
    stream = est.stream()
    stream.push(x[:20])
    with pytest.raises(ValueError, match=r"samples \(n, 3\); got shape \(4, 2\)"):
        stream.push(x[20:24, :2])
    bad = x[20:24].copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="sample 22 .row 2 of this chunk., channel 1 is nan"):
        stream.push(bad)
    np.testing.assert_allclose(stream.push(x[20:]), est.encode([x], per_timestep=True)[0][20:],
                               rtol=RTOL, atol=ATOL)


def test_stream_needs_a_fitted_model_and_a_valid_window():
    from sklearn.exceptions import NotFittedError

    with pytest.raises(NotFittedError):
        TSRep().stream()
    with pytest.raises(ValueError, match="window=0"):
        _fitted("tsrep").stream(window=0)
    with pytest.raises(TypeError, match="CausalCNNEncoder"):
        StreamingEncoder(torch.nn.Linear(2, 2))


def test_step_modules_equal_the_python_stream(tmp_path):
    import onnxruntime as ort

    from src.stream.step_export import export_step_onnx, export_step_torchscript

    est = _fitted("tsrep")
    x = _series(150)
    ref = _push_all(est.stream(), x, None)
    scripted = torch.jit.load(str(export_step_torchscript(est, tmp_path / "step.pt")))
    state = scripted.initial_state()
    parts = []
    for s in _chunks(len(x), None, seed=2):
        z, state = scripted(torch.from_numpy(x[s]), state)
        parts.append(z.numpy())
    np.testing.assert_allclose(np.concatenate(parts), ref, rtol=RTOL, atol=ATOL)
    assert state.shape == (scripted.state_size,)

    session = ort.InferenceSession(str(export_step_onnx(est, tmp_path / "step.onnx", chunk=4)))
    meta = session.get_modelmeta().custom_metadata_map
    assert meta["chunk"] == "4"
    state = np.zeros(int(meta["state_size"]), np.float32)
    state[-int(meta["pool_size"]):] = -np.inf
    parts = []
    for i in range(0, 148, 4):
        z, state = session.run(None, {"x": x[i:i + 4], "state": state})
        parts.append(z)
    np.testing.assert_allclose(np.concatenate(parts), ref[:148], rtol=RTOL, atol=ATOL)
