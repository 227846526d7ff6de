"""Step modules for the robot: the streaming encoder as a pure function with explicit state,
exported to TorchScript and ONNX (no Python package of this project needed to run them).

    step(x (n, C) float32 raw samples, state (S,) float32) -> (z (n, L), state (S,))

z row i is the representation after sample i (as StreamingEncoder.push with no window: the
series since the start, standardised with the run's training statistics inside the module).
The state is one flat vector: for every convolution, in network order, its last span =
(k - 1) * dilation inputs (C_in, span) (zeros at the start), then the running max of the
features (reduced_size,) (-inf at the start). initial_state() gives it (TorchScript); for
ONNX, the model's metadata has state_size and pool_size: np.zeros(state_size) with the last
pool_size entries -inf.

TorchScript takes any chunk size n. ONNX has no running-max operator, so the ONNX graph has
a fixed chunk size (`chunk`, default 1; metadata "chunk") and computes the running max
within the chunk by log2(chunk) shifted maxima. A step module has no window (the windowed
max of StreamingEncoder(window=W) needs the last W features: keep them outside if needed).

Plain-Python use (tests/test_streaming.py runs both):

    m = torch.jit.load("step.pt"); state = m.initial_state()
    z, state = m(torch.from_numpy(chunk), state)          # chunk (n, C) float32

    import onnxruntime as ort
    s = ort.InferenceSession("step.onnx"); meta = s.get_modelmeta().custom_metadata_map
    state = np.zeros(int(meta["state_size"]), np.float32)
    state[-int(meta["pool_size"]):] = -np.inf
    z, state = s.run(None, {"x": sample[None, :].astype(np.float32), "state": state})
"""

from __future__ import annotations

import copy
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from src.io.console import stage
from src.models.encoder import CausalCNNEncoder

log = logging.getLogger(__name__)


class _StepConv(nn.Module):
    """A folded causal convolution on a chunk with its context from the state: the k taps
    of the n new steps are k contiguous slices of [context, chunk], one matrix product."""

    def __init__(self, conv: nn.Conv1d, span: int, offset: int):
        """conv: a CausalConv1d's (weight-normalised) Conv1d, its weights read once."""
        super().__init__()
        k = conv.kernel_size[0]
        w = conv.weight.detach().float()  # (C_out, C_in, k): g v / |v|, computed once
        # (C_out, k * C_in), tap-major: column j * C_in + i is tap j of input channel i
        self.register_buffer("weight", w.permute(0, 2, 1).reshape(w.shape[0], -1).clone())
        self.register_buffer("bias", conv.bias.detach().float().clone()[:, None])
        self.k = k
        self.dilation = conv.dilation[0]
        self.span = span
        self.c_in = conv.in_channels
        self.offset = offset

    def forward(self, h: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """h (C_in, n), state (S,) -> (C_out, n) and the new context (C_in * span,)."""
        n = h.size(1)
        size = self.c_in * self.span
        context = state[self.offset:self.offset + size].reshape(self.c_in, self.span)
        full = torch.cat([context, h], dim=1)  # (C_in, span + n)
        taps = torch.cat([full[:, j * self.dilation:j * self.dilation + n]
                          for j in range(self.k)], dim=0)  # (k * C_in, n)
        out = torch.addmm(self.bias, self.weight, taps)
        return out, full[:, full.size(1) - self.span:].reshape(-1)


class _StepBlock(nn.Module):
    def __init__(self, block: nn.Module, offset: int):
        super().__init__()
        c1, c2 = block.conv1, block.conv2
        self.conv1 = _StepConv(c1.conv, c1.span, offset)
        self.conv2 = _StepConv(c2.conv, c2.span, offset + c1.conv.in_channels * c1.span)
        res = block.residual
        self.project = not isinstance(res, nn.Identity)  # a 1x1 conv when channels change
        self.register_buffer("res_weight", res.weight.detach().float()[:, :, 0].clone()
                             if self.project else torch.zeros(0))
        self.register_buffer("res_bias", res.bias.detach().float().clone()[:, None]
                             if self.project else torch.zeros(0))
        self.slope = float(block.negative_slope)
        self.size = c1.conv.in_channels * c1.span + c2.conv.in_channels * c2.span

    def forward(self, h: Tensor, state: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        a, s1 = self.conv1(h, state)
        a = nn.functional.leaky_relu(a, self.slope)
        a, s2 = self.conv2(a, state)
        a = nn.functional.leaky_relu(a, self.slope)
        if self.project:
            return a + torch.addmm(self.res_bias, self.res_weight, h), s1, s2
        return a + h, s1, s2


class StepEncoder(nn.Module):
    """forward(x (n, C), state (S,)) -> (z (n, L), state (S,)); initial_state() -> (S,).

    chunk: None for any n with torch.cummax (TorchScript), or the fixed n of an ONNX graph
    (running max by shifted maxima)."""

    def __init__(self, encoder: CausalCNNEncoder, mean: Any = None, std: Any = None,
                 chunk: int | None = None):
        super().__init__()
        if not isinstance(encoder, CausalCNNEncoder):
            raise TypeError(f"step export supports CausalCNNEncoder, not "
                            f"{type(encoder).__name__}")
        blocks, offset = [], 0
        for block in encoder.network:
            blocks.append(_StepBlock(block, offset))
            offset += blocks[-1].size
        self.blocks = nn.ModuleList(blocks)
        self.linear = copy.deepcopy(encoder.linear).float()
        self.pool_offset = offset
        self.pool_size = int(encoder.linear.in_features)
        self.state_size = offset + self.pool_size
        self.chunk = 0 if chunk is None else int(chunk)
        c = encoder.in_channels
        self.in_channels = int(c)
        self.register_buffer("mean", torch.zeros(c) if mean is None
                             else torch.as_tensor(np.asarray(mean), dtype=torch.float32).reshape(c))
        self.register_buffer("std", torch.ones(c) if std is None
                             else torch.as_tensor(np.asarray(std), dtype=torch.float32).reshape(c))
        for p in self.parameters():
            p.requires_grad_(False)

    @torch.jit.export
    def initial_state(self) -> Tensor:
        """The state before the first sample: zero contexts, a running max of -inf."""
        state = torch.zeros(self.state_size)
        state[self.pool_offset:] = float("-inf")
        return state

    def forward(self, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        h = ((x - self.mean) / self.std).t()  # (C, n)
        parts: list[Tensor] = []
        for block in self.blocks:
            h, s1, s2 = block(h, state)
            parts.append(s1)
            parts.append(s2)
        if self.chunk == 0:
            h = torch.cummax(h, dim=1)[0]
        else:  # running max over the fixed chunk: maxima with copies shifted 1, 2, 4, ...
            shift = 1
            while shift < self.chunk:
                pad = torch.full((h.size(0), shift), float("-inf"))
                h = torch.maximum(h, torch.cat([pad, h[:, :self.chunk - shift]], dim=1))
                shift *= 2
        h = torch.maximum(h, state[self.pool_offset:].reshape(-1, 1))
        parts.append(h[:, -1])
        return self.linear(h.t()), torch.cat(parts)


def step_module(model: Any, chunk: int | None = None) -> StepEncoder:
    """StepEncoder of a fitted TSRep (with its statistics) or of a bare encoder, eval mode."""
    if hasattr(model, "encoder_"):
        return StepEncoder(model.encoder_, model.mean_, model.std_, chunk=chunk).eval()
    return StepEncoder(model, chunk=chunk).eval()


def export_step_torchscript(model: Any, path: str | Path) -> Path:
    """Write the TorchScript step module (forward, initial_state) of a TSRep or encoder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with stage(f"export: TorchScript step module -> {path}", log):
        torch.jit.save(torch.jit.script(step_module(model)), str(path))
    return path


def export_step_onnx(model: Any, path: str | Path, chunk: int = 1) -> Path:
    """Write the ONNX step model (inputs x (chunk, C) float32, state (S,); outputs z
    (chunk, L), state_out (S,)), metadata state_size, pool_size, chunk. Needs onnx and
    onnxscript (pip install -e '.[export]')."""
    try:
        import onnx
        import onnxscript  # noqa: F401  (torch.onnx's exporter needs it)
    except ImportError as e:
        raise ImportError(f"ONNX export needs onnx and onnxscript: pip install -e '.[export]' "
                          f"({e})") from None
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk={chunk!r}: must be a positive number of samples")
    module = step_module(model, chunk=chunk)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    x = torch.zeros(chunk, module.in_channels)
    registry_log = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registry_log.level
    registry_log.setLevel(logging.ERROR)
    try:
        with stage("export: ONNX step module (torch.export trace)", log), \
                warnings.catch_warnings():
            warnings.simplefilter("ignore")
            program = torch.onnx.export(module, (x, module.initial_state()), dynamo=True,
                                        verbose=False, input_names=["x", "state"],
                                        output_names=["z", "state_out"])
    finally:
        registry_log.setLevel(level)
    program.save(str(path))
    proto = onnx.load(str(path))
    for key, value in (("state_size", module.state_size), ("pool_size", module.pool_size),
                       ("chunk", chunk)):
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, str(value)
    onnx.save(proto, str(path))
    onnx.checker.check_model(str(path))
    return path
