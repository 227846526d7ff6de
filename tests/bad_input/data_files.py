"""Bad-input rows of issue 31: data_files (tests/test_bad_input.py runs them).

Columns by name (src.encode selects a run's channels by name, refuses other names, has the
header=false and columns=[...] overrides), clashes only among the columns used, labels
stripped as column names are, True/False text, repeated header names, complex arrays and
arrays of 0 channels. The encode rows share one tiny dataset=folder run on files
`time,a,b,c` (trained once per session by _abc_run).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from tests.bad_input.kit import (
    TINY,
    Case,
    Ctx,
    _data_error,
    _enc,
    _frame,
    _x,
    folder,
    folder_run,
    npz,
    npz_run,
    write,
)
from tests.conftest import compose_cfg

ABC = ("a", "b", "c")
_RUNS: dict[str, Path] = {}


# ---------------------------------------------------------------- the run trained on a,b,c


def _abc_run(ctx: Ctx) -> Path:
    """A finished tiny dataset=folder run on 8 files `time,a,b,c` (classes x, y; 16 steps),
    trained once per session, with .hydra/config.yaml as the command line writes it."""
    if "abc" not in _RUNS:
        from src.train import run

        base = ctx.request.getfixturevalue("tmp_path_factory").mktemp("abc_run")
        for k, c in enumerate("xy"):
            for i in range(4):
                write(base / "logs" / c / f"s{i}.csv", _frame(16, ABC, seed=10 * k + i))
        run_dir = base / "run"
        run(compose_cfg(["paths.output_dir=unused", "dataset=folder",
                         f"dataset.root={base / 'logs'}", *TINY, "eval.after_train=false"]),
            run_dir)
        (run_dir / ".hydra").mkdir()
        shutil.copy(run_dir / "run_config.yaml", run_dir / ".hydra" / "config.yaml")
        _RUNS["abc"] = run_dir
    return _RUNS["abc"]


def _new(n: int = 3, t: int = 14) -> list[pd.DataFrame]:
    """New series time,a,b,c (other data than the run's training files)."""
    return [_frame(t + i, ABC, seed=100 + i) for i in range(n)]


def _files(ctx: Ctx, name: str, frames: list[pd.DataFrame], header: bool = True) -> Path:
    """ctx.tmp/<name>/s<i>.csv for each frame (its columns in their order)."""
    for i, f in enumerate(frames):
        path = ctx.tmp / name / f"s{i}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        f.to_csv(path, index=False, header=header)
    return ctx.tmp / name


def _encode(ctx: Ctx, input: Path, out: str, *extra: str) -> np.ndarray:
    from src.encode import main

    main([f"run_dir={_abc_run(ctx)}", f"input={input}", f"output={ctx.tmp / out}",
          "progress=false", *extra])
    return np.load(ctx.tmp / out)


def _in_order(ctx: Ctx) -> np.ndarray:
    """The representations of _new() written as time,a,b,c: the reference."""
    return _encode(ctx, _files(ctx, "in_order", _new()), "ref.npy")


def _abc_enc(ctx: Ctx, input: Path, *extra: str) -> list[str]:
    return [f"run_dir={_abc_run(ctx)}", f"input={input}", f"output={ctx.tmp / 'z.npy'}",
            "progress=false", *extra]


# ---------------------------------------------------------------- checks


def _same_as_in_order(ctx: Ctx, _: Any) -> None:
    z, ref = np.load(ctx.tmp / "z.npy"), _in_order(ctx)
    assert z.shape == (3, 4) and np.isfinite(z).all()
    np.testing.assert_array_equal(z, ref)  # float32 exactness: the same series, same order


def _reordered_same_and_position_differs(ctx: Ctx, res: Any) -> None:
    _same_as_in_order(ctx, res)
    # What reading by position did: columns c,a,b fed as a,b,c (the bad case); it differs.
    by_position = _encode(ctx, ctx.tmp / "reordered", "pos.npy", "columns=[c,a,b]")
    assert np.abs(by_position - np.load(ctx.tmp / "z.npy")).max() > 1e-3


def _no_output(ctx: Ctx, _: Any) -> None:
    assert not (ctx.tmp / "z.npy").exists()


def _headerless_same_and_refused_without_override(ctx: Ctx, res: Any) -> None:
    from src.encode import main

    _same_as_in_order(ctx, res)
    with pytest.raises(SystemExit) as e:  # the first data row read as a header: refused
        main(_abc_enc(ctx, ctx.tmp / "no_header"))
    assert "do not match the run's channels ['a', 'b', 'c']" in str(e.value)
    assert "header=false" in str(e.value)


def _npz_same_as_in_order(ctx: Ctx, _: Any) -> None:
    ref = _encode(ctx, _files(ctx, "in_order", [_frame(14, ABC, 7)]), "ref.npy")
    np.testing.assert_array_equal(np.load(ctx.tmp / "z.npy"), ref)


def _positional_like_npz(ctx: Ctx, _: Any) -> None:
    from src.encode import main

    x = np.load(ctx.tmp / "x6.npz")["data"]
    main([f"run_dir={ctx.run}", f"input={ctx.tmp / 'x6.npz'}", f"output={ctx.tmp / 'n.npy'}",
          "progress=false"])
    assert x.shape == (1, 10, 6)
    np.testing.assert_array_equal(np.load(ctx.tmp / "z.npy"), np.load(ctx.tmp / "n.npy"))


def _nothing_trained(ctx: Ctx, _: Any) -> None:
    assert not (ctx.run_dir / "checkpoints").exists()


def _fx_fy_loaded(ctx: Ctx, s: Any) -> None:
    assert s.train.channels == ["fx", "fy"] and s.test.channels == ["fx", "fy"]
    got = {n: x for part in (s.train, s.test) for n, x in zip(part.names, part.series,
                                                              strict=True)}
    for c in ("fault", "normal"):
        for i in range(3):
            np.testing.assert_allclose(got[f"{c}/s{i}.csv"],  # as pandas parses CSV text
                                       _frame(seed=i)[["fx", "fy"]].to_numpy(), rtol=1e-14)


def _labels_merged(ctx: Ctx, s: Any) -> None:
    assert s.train.class_names == ["a", "b", "c"]
    codes = np.concatenate([s.train.labels, s.test.labels])
    names = [*s.train.names, *s.test.names]
    want = {f"d.npz[{i}]": "abc".index(v) for i, v in enumerate("aabbcc" * 2)}
    assert [want[n] for n in names] == codes.tolist()


def _column_c(s: Any) -> None:
    """Each series is its file's column c, 2 * (arange(6) + i), the repeated 'a' unread."""
    for part in (s.train, s.test):
        assert part.channels == ["c"]
        for n, x in zip(part.names, part.series, strict=True):
            i = int(Path(n).stem[1:])
            np.testing.assert_array_equal(x[:, 0], 2 * (np.arange(6.0) + i))


def _labels_csv_merged(ctx: Ctx, s: Any) -> None:
    assert s.train.class_names == ["fault", "normal"]
    for part in (s.train, s.test):
        for n, code in zip(part.names, part.labels, strict=True):
            assert part.class_names[code] == n.split("/")[0]


# ---------------------------------------------------------------- inputs


def _reordered(ctx: Ctx) -> list[str]:
    return _abc_enc(ctx, _files(ctx, "reordered", [f[["time", "c", "a", "b"]] for f in _new()]))


def _renamed(ctx: Ctx) -> list[str]:
    return _abc_enc(ctx, _files(ctx, "renamed", [f.rename(columns={"c": "x"}) for f in _new()]))


def _override(ctx: Ctx) -> list[str]:
    frames = [f.rename(columns={"a": "p", "b": "q", "c": "r"})[["time", "r", "p", "q"]]
              for f in _new()]
    return _abc_enc(ctx, _files(ctx, "named_otherwise", frames), "columns=[p,q,r]")


def _headerless(ctx: Ctx) -> list[str]:
    frames = [f[list(ABC)] for f in _new()]
    return _abc_enc(ctx, _files(ctx, "no_header", frames, header=False), "header=false")


def _abc_npz(ctx: Ctx) -> list[str]:
    x = _frame(14, ABC, 7)[list(ABC)].to_numpy()[None]
    np.savez(ctx.tmp / "abc.npz", data=x)
    return _abc_enc(ctx, ctx.tmp / "abc.npz")


def _six_columns(ctx: Ctx) -> list[str]:
    x = _x(1, 10, 6)
    np.savez(ctx.tmp / "x6.npz", data=x)
    write(ctx.tmp / "new" / "a.csv", pd.DataFrame(x[0], columns=[f"ch{j}" for j in range(6)]))
    return _enc(ctx, input=ctx.tmp / "new")


def _sensor_clash(root: Path) -> Path:
    """Every file gets both ' Force Sensor 1' and 'Force Sensor 1' (the rotor-rig archive)."""
    for path in sorted(root.glob("*/*.csv")):
        f = pd.read_csv(path)
        f[" Force Sensor 1"], f["Force Sensor 1"] = 1.0, 2.0
        f.to_csv(path, index=False)
    return root


def _clash_folder(ctx: Ctx) -> Path:
    return _sensor_clash(folder(ctx))


def _load(root: Path, **kw: Any) -> Any:
    from src.data.series_files import load_folder

    return load_folder(root, **{"test_fraction": 0.34, **kw})


def _labels_csv(root: Path) -> None:
    rows = [f"{p.relative_to(root).as_posix()},{' ' * (i % 2)}{p.parent.name}"
            for i, p in enumerate(sorted(root.glob("*/*.csv")))]
    (root / "labels.csv").write_text("file,label\n" + "\n".join(rows) + "\n")


def _csv_with(text: str, name: str = "normal/s1.csv"):
    return lambda root: (root / name).write_text(text)


def _load_npz(path: Path) -> Any:
    from src.data.series_files import load_npz

    return load_npz(path, test_fraction=0.5)


def _dup_parquet(ctx: Ctx, columns: list[str] | None) -> Any:
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = ctx.tmp / "pq"
    for c in ("x", "y"):
        for i in range(3):
            (root / c).mkdir(parents=True, exist_ok=True)
            v = np.arange(6.0) + i
            pq.write_table(pa.table([v, v, v * 2], names=["a", "a", "c"]),
                           root / c / f"s{i}.parquet")
    return _load(root, columns=columns)


# ---------------------------------------------------------------- the rows


CASES: list[Case] = [
    # ------------------------------------------------ src.encode: columns by name
    Case("data-encode-reordered-columns-by-name", "encode", _reordered,
         ("encoded 3 series (3 channels",), raises=None,
         check=_reordered_same_and_position_differs),
    Case("data-encode-renamed-columns-refused", "encode", _renamed,
         ("renamed/s0.csv: columns ['a', 'b', 'x'] do not match the run's channels "
          "['a', 'b', 'c'] (missing ['c']; not in the run: ['x'])", "columns=[...]",
          "header=false"), check=_no_output),
    Case("data-encode-columns-override", "encode", _override, ("encoded 3 series",),
         raises=None, check=_same_as_in_order),
    Case("data-encode-header-false", "encode", _headerless, ("encoded 3 series",),
         raises=None, check=_headerless_same_and_refused_without_override),
    Case("data-encode-npz-by-position", "encode", _abc_npz, ("encoded 1 series",),
         raises=None, warns=".npz arrays have no channel names: channels are taken by "
                            "position as the run's ['a', 'b', 'c']",
         check=_npz_same_as_in_order),
    Case("data-encode-run-without-names-by-position", "encode", _six_columns,
         ("encoded 1 series (6 channels",), raises=None,
         warns="the run records no channel names (its training data had none): columns are "
               "taken by position", check=_positional_like_npz),
    # ------------------------------------------------ clashes only among the columns used
    Case("data-folder-clash-in-unused-column-loads", "load_folder",
         lambda c: (lambda: _load(_clash_folder(c), columns=["fx", "fy"])), raises=None,
         check=_fx_fy_loaded),
    Case("data-folder-clash-in-used-column-refused", "load_folder",
         lambda c: (lambda: _load(_clash_folder(c))),
         ("fault/s0.csv: columns ' Force Sensor 1' and 'Force Sensor 1' are both "
          "'Force Sensor 1' once surrounding spaces are stripped",), raises=_data_error()),
    Case("data-folder-clash-in-selected-column-refused", "load_folder",
         lambda c: (lambda: _load(_clash_folder(c), columns=["fx", "Force Sensor 1"])),
         ("fault/s0.csv: columns ' Force Sensor 1' and 'Force Sensor 1' are both",),
         raises=_data_error()),
    # ------------------------------------------------ labels, cells, headers, arrays
    Case("data-labels-stripped-one-class", "load_npz", lambda c: (lambda: _load_npz(npz(
        c, labels=np.array([" a", "a", "b ", "b", "c", "c"] * 2)))), raises=None,
         warns="labels stripped of surrounding spaces (as column names are): ' a' -> 'a', "
               "'b ' -> 'b'; now one class each: 'a' (' a' and 'a'), 'b' ('b' and 'b ')",
         check=_labels_merged),
    Case("data-labels-csv-stripped-one-class", "load_folder", lambda c: (lambda: _load(
        _csv_root(c), labels="labels.csv")), raises=None,
         warns="' fault' -> 'fault', ' normal' -> 'normal'", check=_labels_csv_merged),
    Case("data-csv-true-false-refused", "train", lambda c: folder_run(c, _csv_with(
        "time,fx,fy\n0,1,True\n1,2,False\n")),
         ("normal/s1.csv: non-numeric value 'True' in column 'fy', data row 0",
          "True/False values are not read as 1/0"), check=_nothing_trained),
    Case("data-csv-duplicated-header-refused", "train", lambda c: folder_run(c, _csv_with(
        "time,fx,fx\n0,1,2\n1,2,3\n")),
         ("normal/s1.csv: column 'fx' appears 2 times in the header",),
         forbid=("fx.1", "differ from those of"), check=_nothing_trained),
    Case("data-parquet-duplicated-column-unused-loads", "load_folder",
         lambda c: (lambda: _dup_parquet(c, ["c"])), raises=None,
         check=lambda c, s: _column_c(s)),
    Case("data-parquet-duplicated-column-used-refused", "load_folder",
         lambda c: (lambda: _dup_parquet(c, None)),
         ("x/s0.parquet: column 'a' appears 2 times in the header",), raises=_data_error()),
    Case("data-parquet-numeric-text-refused", "load_folder",
         lambda c: (lambda: _load(_text_parquet(c))),
         ("normal/s0.parquet: non-numeric value '0.5' in column 'fy', data row 0",
          "a text column"), raises=_data_error()),
    Case("data-npz-complex-refused", "train",
         lambda c: npz_run(c, data=_x(12) + 1j * _x(12)),
         ("d.npz: 'data' is complex (dtype complex128); sensor series must be real",),
         check=_nothing_trained),
    Case("data-npz-zero-channels", "train",
         lambda c: npz_run(c, data=np.zeros((12, 20, 0))),
         ("series d.npz[0] has 0 channels (shape (20, 0))",), forbid=("length 0",),
         check=_nothing_trained),
]


def _csv_root(ctx: Ctx) -> Path:
    root = folder(ctx)
    _labels_csv(root)
    return root


def _text_parquet(ctx: Ctx) -> Path:
    root = folder(ctx, ".parquet")
    write(root / "normal" / "s0.parquet", _frame().assign(fy="0.5"))
    return root
