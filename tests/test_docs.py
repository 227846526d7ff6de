"""Every command in README.md and docs/*.md runs as written: the project's tools are called
through the virtual environment (`.venv/bin/python -m src.X`, `.venv/bin/pip`, ...; the
README's "One way to call the tools" says why), every `-m src.X` names a module that runs
as a program, and the documented snippets that load an exported encoder give its numbers."""

from __future__ import annotations

import re
import shlex
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
# Programs installed into .venv (by `make install`) that a doc may tell the reader to run.
TOOLS = ("python", "python3", "pip", "pip3", "pytest", "tensorboard", "mlflow", "wandb", "ruff")
VENV_BIN = ".venv/bin/"
NOT_SHELL = ("python", "py", "yaml", "text", "markdown", "json", "toml")
SEPARATORS = {"&&", "||", ";", "|", "(", ")", "do", "then", "else", "{", "}", "!", "time",
              "timeout", "nohup", "exec", "env", "sudo", "$"}
# `python -m ...`, `pip install ...` anywhere (comments too), not a path's last part
LOOSE = re.compile(r"(?<![\w./$=\[,-])(python3?|pip3?) (-m|-c|install)\b")
MODULE = re.compile(r"python3? -m (src(?:\.\w+)+)")
FENCE = re.compile(r"^(\s*)(```+|~~~+)\s*([\w+-]*)")
INLINE = re.compile(r"(?<!`)`([^`]+)`(?!`)")


class Code(NamedTuple):
    """One piece of code in a page: a line of a code block or an inline code span."""

    file: Path
    line: int  # 1-based
    text: str
    lang: str  # the block's language ("" unlabelled, "inline" for a span)


def _spans(path: Path, first: int, lines: list[str]) -> Iterator[Code]:
    """The inline code spans of a paragraph that starts at line `first` (a span may run over
    a line break: it is read as one line); a one-word span names something (`mlflow`, the
    package) and is left out."""
    text = "\n".join(lines)
    for m in INLINE.finditer(text):
        span = " ".join(m.group(1).split())
        if " " in span and not span.startswith("<!--"):
            yield Code(path, first + text.count("\n", 0, m.start()), span, "inline")


def code_pieces(path: Path) -> Iterator[Code]:
    """The lines of every fenced or indented code block of a markdown page, and every inline
    code span of more than one word outside them; HTML comments (the `<!-- table: python -m
    src.report ... -->` markers that src.doc_tables reads) are no code."""
    fence: tuple[str, str] | None = None  # (the fence's characters, the block's language)
    para: list[str] = []  # the prose paragraph being read, from line `start`
    start = 0
    for n, line in enumerate(path.read_text().splitlines(), 1):
        m = FENCE.match(line)
        indented = line.startswith("    ") and not line.lstrip().startswith(("-", "*", "|"))
        prose = fence is None and not m and bool(line.strip()) and not indented
        if not prose and para:
            yield from _spans(path, start, para)
            para = []
        if fence is None and m:
            fence = (m.group(2), m.group(3).lower())
        elif fence is not None and m and m.group(2).startswith(fence[0]) and not m.group(3):
            fence = None
        elif fence is not None:
            if not line.lstrip().startswith("<!--"):
                yield Code(path, n, line, fence[1])
        elif indented:  # an indented code block
            yield Code(path, n, line, "")
        elif prose and not line.lstrip().startswith("<!--"):
            start = start if para else n
            para.append(line)
    if para:
        yield from _spans(path, start, para)


def _words(line: str) -> list[str]:
    """Shell words and operators of one line, its comment dropped; [] where it is no shell."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|()")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    try:
        return list(lexer)
    except ValueError:  # an unbalanced quote: prose or a continued line, not a command
        return []


def programs(line: str, subshells: bool = True) -> list[str]:
    """The program of each simple command of a shell line (`A=1 prog args && prog2 ...`:
    [prog, prog2]); environment assignments before a program are skipped. subshells=False:
    a parenthesis starts no command (prose quoted in a span: `pack it again (python ...)`)."""
    out, start = [], True
    for word in _words(line):
        if word in ("(", ")") and not subshells:
            continue
        if word in SEPARATORS or set(word) <= set(";&|()"):
            start = True
        elif start and (re.fullmatch(r"[A-Za-z_]\w*=.*", word)
                        or re.fullmatch(r"[\d.]+[smhd]?", word)):  # A=1 prog, timeout 900 prog
            continue
        elif start:
            out.append(word)
            start = False
    return out


def bare_tools(piece: Code) -> list[str]:
    """The tools a piece of code calls without the .venv/bin/ prefix: the programs of a shell
    line or inline span, and a `python -m` / `pip install` in a code block's comment. (A span
    that quotes a program's message, `usage: python -m ...`, is no command.)"""
    if piece.lang == "inline":
        return [p for p in programs(piece.text, subshells=False) if p in TOOLS]
    m = re.search(r"(^|\s)#", piece.text)
    code, comment = (piece.text[:m.start()], piece.text[m.start():]) if m else (piece.text, "")
    found = [] if piece.lang in NOT_SHELL else [p for p in programs(code) if p in TOOLS]
    return found + [m.group(0) for m in LOOSE.finditer(comment)]


def test_every_doc_command_calls_the_venvs_tools():
    bad = [f"{p.file.relative_to(REPO)}:{p.line}: {tool!r} in {p.text.strip()!r}"
           for path in DOCS for p in code_pieces(path) for tool in bare_tools(p)]
    assert not bad, (f"{len(bad)} doc commands call a tool without {VENV_BIN} (the README's "
                     "'One way to call the tools'):\n" + "\n".join(bad))


def _runs_as_program(module: str) -> bool:
    """src.a.b names src/a/b.py with a __main__ guard, or a package src/a/b/ with __main__.py."""
    path = REPO.joinpath(*module.split("."))
    if (path / "__main__.py").is_file():
        return True
    file = path.with_suffix(".py")
    return file.is_file() and re.search(r"^if __name__ == [\"']__main__[\"']:", file.read_text(),
                                        re.M) is not None


def test_every_documented_module_runs_as_a_program():
    modules = {(m, p.file.relative_to(REPO), p.line) for path in DOCS for p in code_pieces(path)
               for m in MODULE.findall(p.text)}
    assert len({m for m, _, _ in modules}) >= 10  # the scan sees the docs' commands
    bad = [f"{f}:{n}: {m}" for m, f, n in sorted(modules, key=str) if not _runs_as_program(m)]
    assert not bad, "documented `python -m` modules that do not run as programs:\n" + "\n".join(bad)


@pytest.mark.parametrize("line, expected", [
    ("python -m src.train", ["python"]),
    (".venv/bin/python -m src.train threads=1", []),
    ("THREADS=1 python ../x.py && cd .. && \"$OLDPWD/.venv/bin/python\" -m src.x", ["python"]),
    ("for m in a b; do pytest -q; done", ["pytest"]),
    ("make train ARGS=\"threads=1\"   # then: python -m src.report x", ["python -m"]),
    ("src/train.py  entry point", []),
    ("timeout 900 pytest tests/test_docs.py", ["pytest"]),
    ("--logger=[tensorboard,mlflow] logger=mlflow", []),
])
def test_the_scan_finds_bare_tools(line, expected):
    assert bare_tools(Code(REPO, 1, line, "bash")) == expected


def test_the_scan_reads_blocks_spans_and_skips_html_comments(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("Run `pip install x` (`mlflow`, `usage: python -m src.a`) then `python\n"
                    "-m src.b`\n\n```bash\npython -m src.a\n```\n\n"
                    "    tensorboard --logdir outputs\n\n<!-- table: python -m src.report r -->\n"
                    "```python\nimport os  # python -m nothing here is a shell\n```\n")
    found = {(p.line, tool) for p in code_pieces(page) for tool in bare_tools(p)}
    assert found == {(1, "pip"), (1, "python"), (5, "python"), (8, "tensorboard"),
                     (12, "python -m")}


# --- the documented snippets that load an exported encoder -----------------------------------

def _snippet(page: str, needle: str) -> str:
    """The python code block of docs/<page> that contains `needle`."""
    blocks = re.findall(r"```python\n(.*?)```", (REPO / "docs" / page).read_text(), re.S)
    hits = [b for b in blocks if needle in b]
    assert len(hits) == 1, f"docs/{page}: {len(hits)} python blocks hold {needle!r}"
    return hits[0]


@pytest.fixture(scope="module")
def small_encoder_and_batch():
    """A small causal CNN encoder (eval mode) and a right-zero-padded numpy batch x (B, T, C)
    with its lengths (B,)."""
    from src.models.encoder import CausalCNNEncoder

    torch.manual_seed(0)
    enc = CausalCNNEncoder(in_channels=3, channels=8, depth=3, reduced_size=8, out_dim=4,
                           kernel_size=3, negative_slope=0.01).eval()
    rng = np.random.default_rng(0)
    lengths = np.array([30, 12, 5], dtype=np.int64)
    x = rng.normal(size=(3, 30, 3)).astype(np.float32)
    x[np.arange(30)[None, :] >= lengths[:, None]] = 0.0
    with torch.no_grad():
        z = enc(torch.from_numpy(x), torch.from_numpy(lengths)).numpy()
    return enc, x, lengths, z


def _onnx_like_the_export(path: Path) -> Path:
    """A small ONNX model with the exported encoder's interface (inputs x float32 (B, T, C)
    and lengths int64 (B,), output z (B, C)): z = max over time of x, plus the length."""
    import onnx
    from onnx import TensorProto, helper

    nodes = [helper.make_node("ReduceMax", ["x"], ["m"], axes=[1], keepdims=0),
             helper.make_node("Cast", ["lengths"], ["lf"], to=TensorProto.FLOAT),
             helper.make_node("Unsqueeze", ["lf", "one"], ["l2"]),
             helper.make_node("Add", ["m", "l2"], ["z"])]
    graph = helper.make_graph(
        nodes, "like_export",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["B", "T", 3]),
         helper.make_tensor_value_info("lengths", TensorProto.INT64, ["B"])],
        [helper.make_tensor_value_info("z", TensorProto.FLOAT, ["B", 3])],
        initializer=[helper.make_tensor("one", TensorProto.INT64, [1], [1])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def test_the_documented_onnx_snippet_runs_a_model_of_the_exports_interface(
        small_encoder_and_batch, tmp_path, monkeypatch):
    """The docs' three lines, through ONNX Runtime, on a model with the export's input and
    output names and dtypes (the export itself takes minutes: the slow test below)."""
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    _, x, lengths, _ = small_encoder_and_batch
    _onnx_like_the_export(tmp_path / "encoder.onnx")
    monkeypatch.chdir(tmp_path)
    scope = {"x": x.astype(np.float64), "lengths": lengths.astype(np.int32)}  # cast by the snippet
    exec(_snippet("usage_python.md", "ort.InferenceSession(\"encoder.onnx\")"), scope)
    np.testing.assert_allclose(scope["z"], x.max(axis=1) + lengths[:, None], rtol=1e-6)


@pytest.mark.slow  # torch.onnx.export of even a small encoder takes ~2 minutes on 2 cores
def test_the_documented_onnx_snippet_runs_the_export(small_encoder_and_batch, tmp_path,
                                                      monkeypatch):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    pytest.importorskip("onnxscript")
    from src.export import export_onnx

    enc, x, lengths, z = small_encoder_and_batch
    export_onnx(enc, tmp_path / "encoder.onnx")
    monkeypatch.chdir(tmp_path)
    scope = {"x": x, "lengths": lengths}
    exec(_snippet("usage_python.md", "ort.InferenceSession(\"encoder.onnx\")"), scope)
    assert scope["z"].shape == (3, 4)
    np.testing.assert_allclose(scope["z"], z, atol=1e-5)


def test_the_documented_torchscript_snippet_runs_the_export(small_encoder_and_batch, tmp_path,
                                                             monkeypatch):
    from src.export import export_torchscript

    enc, x, lengths, z = small_encoder_and_batch
    export_torchscript(enc, tmp_path / "encoder.pt")
    monkeypatch.chdir(tmp_path)
    scope = {"x": x, "lengths": lengths, "torch": torch}
    exec(_snippet("usage_python.md", "torch.jit.load(\"encoder.pt\")"), scope)
    np.testing.assert_allclose(scope["z"].detach().numpy(), z, atol=1e-6)
