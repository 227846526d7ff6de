"""Export a trained encoder for use without this package: TorchScript, and ONNX.

    python -m src.export run_dir=<run> output=<encoder.pt | encoder.onnx>

Both exports take a fitted TSRep (the exported module then standardises its input with the
training statistics) or a bare CausalCNNEncoder, fold the weight normalisation into plain
convolution weights, and keep the batch size and the series length dynamic:

    forward(x (B, T, C) float32, right-padded, lengths (B,) int64) -> (B, L)

TorchScript (torch.jit.load) also has per_timestep(x) -> (B, T, L). ONNX has inputs "x" and
"lengths" and output "z", instance representations only (ONNX has no running max for the
per-step output). The output needs no gradient (the weights are frozen: `.numpy()` works on
it). `lengths` must lie in [1, T] (T = x.shape[1]): the TorchScript module raises
torch.jit.Error, whose last line is "RuntimeError: lengths[i] = <bad>: each length must lie
in [1, T] = [1, <T>] ..." (the Python module raises that RuntimeError itself); ONNX has no operator that raises at run time, so its rows of a bad length
come out as NaN (never a number that looks valid). Its convolutions always pad on the left instead of taking the PyTorch
encoder's 1x1 shortcut for dilations that reach past the series (same numbers, a static
graph; slower on series much shorter than the largest dilation).
"""

from __future__ import annotations

import copy
import logging
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn.utils import parametrize

from src.io.console import stage
from src.models.encoder import CausalCNNEncoder, CausalConv1d, masked_max_pool

FORMATS = {".pt": "torchscript", ".onnx": "onnx"}

log = logging.getLogger(__name__)


def fold_weight_norm(encoder: nn.Module) -> nn.Module:
    """A copy of `encoder` whose weight-normalised convolutions are plain nn.Conv1d layers
    holding the effective weights g * v / |v| (the original is untouched)."""
    folded = copy.deepcopy(encoder)
    # Not parametrize.remove_parametrizations: a deep copy shares its parametrized class with
    # the original, and removing the parametrization from one breaks the other.
    for name, m in list(folded.named_modules()):
        if not parametrize.is_parametrized(m):
            continue
        if not isinstance(m, nn.Conv1d):
            raise TypeError(f"{name}: cannot fold the parametrization of a {type(m).__name__}")
        plain = nn.Conv1d(m.in_channels, m.out_channels, m.kernel_size, stride=m.stride,
                          padding=m.padding, dilation=m.dilation, groups=m.groups,
                          bias=m.bias is not None)
        with torch.no_grad():
            plain.weight.copy_(m.weight)
            if m.bias is not None:
                plain.bias.copy_(m.bias)
        parent, _, attr = name.rpartition(".")
        setattr(folded.get_submodule(parent), attr, plain)
    return folded


class _PaddedCausalConv1d(nn.Module):
    """A folded CausalConv1d that always pads reach = (k - 1) d steps on the left: exact for
    every length, with no branch on it (the shortcut of CausalConv1d is a shape branch)."""

    def __init__(self, conv: CausalConv1d):
        super().__init__()
        self.conv = conv.conv
        self.reach = (conv.kernel_size - 1) * conv.dilation

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(nn.functional.pad(x, (self.reach, 0)))


BAD_LENGTHS = ("raise", "nan")  # what forward does with a length outside [1, T]


def _check_lengths(x: Tensor, lengths: Tensor) -> None:
    """RuntimeError (TorchScript-compatible) unless lengths is (B,) with 1 <= lengths <= T
    for x (B, T, C): a length 0 gives no step to pool (NaN), one above T reads padding that
    is not there."""
    if lengths.dim() != 1 or lengths.size(0) != x.size(0):
        raise RuntimeError("lengths must have shape (B,) = (" + str(x.size(0)) + ",); got "
                           + str(list(lengths.shape)))
    t = x.size(1)
    if lengths.numel() > 0:
        low, high = int(lengths.min()), int(lengths.max())
        if low < 1 or high > t:
            bad = low if low < 1 else high
            row = int(torch.nonzero(lengths == bad)[0, 0])
            raise RuntimeError("lengths[" + str(row) + "] = " + str(bad) + ": each length "
                               "must lie in [1, T] = [1, " + str(t) + "] (T = x.shape[1], "
                               "the padded length)")


class ExportedEncoder(nn.Module):
    """What is exported: standardisation (x - mean) / std, the encoder's folded causal
    network, the max pool over valid steps, the linear head.

    forward: x (B, T, C), lengths (B,) -> (B, L); per_timestep: x (B, T, C) -> (B, T, L).
    """

    def __init__(self, encoder: CausalCNNEncoder, mean: np.ndarray | Tensor | None = None,
                 std: np.ndarray | Tensor | None = None, static_padding: bool = False,
                 bad_lengths: str = "raise"):
        super().__init__()
        if bad_lengths not in BAD_LENGTHS:
            raise ValueError(f"bad_lengths must be one of {BAD_LENGTHS}; got {bad_lengths!r}")
        self.raise_on_bad_lengths = bad_lengths == "raise"
        if not isinstance(encoder, CausalCNNEncoder):
            raise TypeError(f"export supports CausalCNNEncoder, not {type(encoder).__name__}")
        folded = fold_weight_norm(encoder).eval()
        if static_padding:
            for name, m in list(folded.named_modules()):
                if isinstance(m, CausalConv1d):
                    parent, _, attr = name.rpartition(".")
                    setattr(folded.get_submodule(parent), attr, _PaddedCausalConv1d(m))
        self.network = folded.network
        self.linear = folded.linear
        self.in_channels = encoder.in_channels
        c = encoder.in_channels
        self.register_buffer("mean", torch.zeros(c) if mean is None
                             else torch.as_tensor(mean, dtype=torch.float32).reshape(c))
        self.register_buffer("std", torch.ones(c) if std is None
                             else torch.as_tensor(std, dtype=torch.float32).reshape(c))
        for p in self.parameters():  # an inference module: outputs without autograd history
            p.requires_grad_(False)

    def _features(self, x: Tensor) -> Tensor:
        """x (B, T, C) -> per-step features (B, reduced_size, T)."""
        if x.dim() != 3 or x.size(2) != self.in_channels:
            raise ValueError(f"expected x of shape (B, T, {self.in_channels})")
        return self.network(((x - self.mean) / self.std).transpose(1, 2))

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        if self.raise_on_bad_lengths:
            _check_lengths(x, lengths)
            return self.linear(masked_max_pool(self._features(x), lengths))
        z = self.linear(masked_max_pool(self._features(x), lengths))
        bad = (lengths < 1) | (lengths > x.size(1))
        return torch.where(bad[:, None], torch.full_like(z, float("nan")), z)

    @torch.jit.export
    def per_timestep(self, x: Tensor) -> Tensor:
        h = torch.cummax(self._features(x), dim=-1)[0]
        return self.linear(h.transpose(1, 2))


def exportable(model: Any, mean: np.ndarray | None = None, std: np.ndarray | None = None,
               static_padding: bool = False, bad_lengths: str = "raise") -> ExportedEncoder:
    """ExportedEncoder of a fitted TSRep (with its statistics) or of an encoder (with the
    given statistics, none by default), in eval mode; bad_lengths: see BAD_LENGTHS."""
    if hasattr(model, "encoder_"):
        model, mean, std = model.encoder_, model.mean_, model.std_
    elif hasattr(model, "n_channels_in_") or type(model).__name__ == "TSRep":
        raise ValueError("the TSRep is not fitted: call fit() or TSRep.from_run() first")
    return ExportedEncoder(model, mean, std, static_padding=static_padding,
                           bad_lengths=bad_lengths).eval()


def export_torchscript(model: Any, path: str | Path) -> Path:
    """Write a TorchScript module (forward and per_timestep) of a fitted TSRep or an encoder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with stage(f"export: TorchScript -> {path}", log):
        torch.jit.save(torch.jit.script(exportable(model)), str(path))
    return path


def export_onnx(model: Any, path: str | Path, opset: int | None = None) -> Path:
    """Write an ONNX model (inputs x (B, T, C) float32 and lengths (B,) int64, output z (B, L))
    of a fitted TSRep or an encoder; batch and length are dynamic. Needs `onnx` and
    `onnxscript` (pip install -e '.[export]')."""
    try:
        import onnx
        import onnxscript  # noqa: F401  (torch.onnx's exporter needs it)
    except ImportError as e:
        raise ImportError(f"ONNX export needs onnx and onnxscript: pip install -e '.[export]' "
                          f"({e})") from None
    module = exportable(model, static_padding=True, bad_lengths="nan")  # ONNX cannot raise
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = 16  # any example length: with static padding the graph has no branch on it
    x = torch.zeros(2, t, module.in_channels)
    lengths = torch.tensor([t, t // 2])
    batch, length = torch.export.Dim("batch"), torch.export.Dim("length")
    registry_log = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registry_log.level
    registry_log.setLevel(logging.ERROR)  # "torchvision is not installed" notices
    try:
        with stage("export: ONNX, tracing the encoder with torch.export (the long step)", log), \
                warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*axis name.*")
            warnings.filterwarnings("ignore", message=".*LeafSpec.*")
            program = torch.onnx.export(module, (x, lengths), dynamo=True, verbose=False,
                                        input_names=["x", "lengths"], output_names=["z"],
                                        dynamic_shapes=({0: batch, 1: length}, {0: batch}),
                                        opset_version=opset)
    finally:
        registry_log.setLevel(level)
    with stage(f"export: ONNX, writing and checking {path}", log):
        program.save(str(path))
        onnx.checker.check_model(str(path))
    return path


def main(argv: list[str] | None = None) -> None:
    from omegaconf import OmegaConf

    from src.api import TSRep
    from src.data.series import DataError
    from src.io.commands import exit_on_help, python
    from src.io.console import cli_logging
    from src.run.load import RunError
    from src.run.outputs import check_output_path

    argv = sys.argv[1:] if argv is None else argv
    exit_on_help(argv, __doc__)
    args = OmegaConf.to_container(OmegaConf.from_dotlist(argv))
    unknown = sorted(set(args) - {"run_dir", "output", "checkpoint"})
    if unknown or "run_dir" not in args or "output" not in args:
        raise SystemExit(f"usage: {python()} -m src.export run_dir=<run> output=<encoder.pt | "
                         "encoder.onnx> [checkpoint=last.ckpt]"
                         + (f"\nerror: unknown keys {unknown}" if unknown else ""))
    out = Path(str(args["output"]))
    if out.suffix not in FORMATS:
        raise SystemExit(f"error: output {out}: use .pt (TorchScript) or .onnx")
    try:
        check_output_path(out, tuple(FORMATS))
    except DataError as e:
        raise SystemExit(f"error: {e}") from None
    cli_logging()  # the stage lines on the console
    try:
        model = TSRep.from_run(args["run_dir"], **({"checkpoint": args["checkpoint"]}
                                                    if "checkpoint" in args else {}))
    except RunError as e:
        raise SystemExit(f"error: {e}") from None
    (export_torchscript if FORMATS[out.suffix] == "torchscript" else export_onnx)(model, out)
    print(f"exported the encoder of {args['run_dir']} ({FORMATS[out.suffix]}) -> {out}")


if __name__ == "__main__":
    main()
