"""Bad-input rows of issue 31: stores (tests/test_bad_input.py runs them).

Packed stores (src.data.pack, src.data.packed, src.data.checksums) edited after packing:
checksums of the arrays and the statistics verified on open, label codes bounds-checked,
the statistics sanity-checked on their own, the partial folders of killed packs removed.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tests.bad_input.kit import TINY, Case, Ctx, _data_error, api

N_TRAIN, N_TEST, CHANNELS = 12, 6, 2


# ---------------------------------------------------------------- stores and their edits


def _series(n: int, seed: int) -> list[np.ndarray]:
    """n float32 series (16..23 steps, 2 channels): channel 0 offset 5, channel 1 scale 3."""
    rng = np.random.default_rng(seed)
    return [(rng.normal(size=(16 + i % 8, CHANNELS)) * [1.0, 3.0] + [5.0, 0.0]
             ).astype(np.float32) for i in range(n)]


def store(ctx: Ctx, edit: Callable[[Path], Any] | None = None,
          classes: tuple[str, ...] = ("a", "b", "c"), constant: bool = False,
          name: str = "store") -> Path:
    """A packed store (12 train, 6 test series, ragged, 2 channels, labelled with `classes`)
    written by src.data.pack's write_store, then edit(store). constant: channel 1 is 2.5."""
    from src.data.series import SeriesSet
    from src.data.store_writer import SplitSource, write_store

    def split(n: int, seed: int) -> SplitSource:
        series = _series(n, seed)
        if constant:
            for x in series:
                x[:, 1] = 2.5
        return SplitSource.of(SeriesSet(series, np.arange(n) % len(classes), list(classes),
                                        source=f"synthetic{seed}"))

    path = write_store(ctx.tmp / name, {"train": split(N_TRAIN, 0), "test": split(N_TEST, 1)},
                       CHANNELS, dataset={"name": "synthetic"}, progress=False)
    if edit is not None:
        edit(path)
    return path


def manifest(path: Path) -> dict[str, Any]:
    return json.loads((path / "manifest.json").read_text())


def edit_manifest(change: Callable[[dict[str, Any]], Any]) -> Callable[[Path], None]:
    """An edit of the store's manifest.json by change(manifest) (in place)."""
    def edit(path: Path) -> None:
        m = manifest(path)
        change(m)
        (path / "manifest.json").write_text(json.dumps(m, indent=2))
    return edit


def stats_edit(stat: str, value: Any) -> Callable[[Path], None]:
    """Set the train statistic `stat` (mean or std, all_steps rule): `value` a list replaces
    it, else channel 0 gets value."""
    def change(m: dict[str, Any]) -> None:
        entry = m["splits"]["train"]["stats"]["all_steps"]
        if isinstance(value, list):
            entry[stat] = value
        else:
            entry[stat][0] = value
    return edit_manifest(change)


def _offsets(path: Path, split: str = "train") -> np.ndarray:
    return np.load(path / split / "offsets.npy")


def move_boundary(path: Path) -> None:
    """Series 3 of train ends one step later, series 4 starts one later: still increasing,
    the same total, so only the checksum can tell."""
    offsets = _offsets(path)
    offsets[4] += 1
    np.save(path / "train" / "offsets.npy", offsets)


def edit_value(path: Path) -> None:
    """One finite value of train series 2 changed by +1 in place (same size, same dtype)."""
    values = np.load(path / "train" / "values.npy", mmap_mode="r+")
    values[int(_offsets(path)[2]) + 5, 1] += 1.0
    values.flush()
    del values


def set_label(split: str, i: int, code: int) -> Callable[[Path], None]:
    def edit(path: Path) -> None:
        labels = np.load(path / split / "labels.npy")
        labels[i] = code
        np.save(path / split / "labels.npy", labels)
    return edit


def _drop_labels(path: Path) -> None:
    (path / "train" / "labels.npy").unlink()


def _labels_of_unlabelled(path: Path) -> None:
    """labels.npy in a split the manifest calls unlabelled (with the checksums made to agree:
    only the consistency check can refuse it)."""
    from src.data import checksums

    m = manifest(path)
    m["splits"]["test"]["labelled"] = False
    m["checksums"] = checksums.record(path, m)
    (path / "manifest.json").write_text(json.dumps(m, indent=2))


def _append_bytes(path: Path) -> None:
    with open(path / "train" / "values.npy", "ab") as f:
        f.write(b"\0" * 64)


def as_version_1(m: dict[str, Any]) -> None:
    """What src.data.pack wrote before the checksums: version 1, no "checksums"."""
    m["version"] = 1
    del m["checksums"]


def _swap_class_names(m: dict[str, Any]) -> None:
    m["splits"]["train"]["class_names"] = ["b", "a", "c"]


def packed_run(ctx: Ctx, edit: Callable[[Path], Any] | None = None, *extra: str,
               **kw: Any) -> list[str]:
    """Overrides of a tiny dataset=packed run on store(ctx, edit, **kw)."""
    return ["dataset=packed", f"dataset.path={store(ctx, edit, **kw)}", *TINY, *extra]


def _load(path: Path, verify: str | None = None):
    from src.data.packed import load_packed

    return load_packed(path) if verify is None else load_packed(path, verify)


# ---------------------------------------------------------------- checks of the results


def streamed(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The train mean and std computed from the values themselves (one streaming pass)."""
    from src.data.packed import stream_stats

    train = _load(path, "off").train
    mean, std, _ = stream_stats(train.values, train.offsets)
    return mean, std


def checkpoint_stats(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """The standardisation statistics saved in the run's checkpoint (float64 (C,))."""
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)
    found = [v for v in ckpt.values() if isinstance(v, dict) and "mean" in v and "std" in v]
    assert len(found) == 1, list(ckpt)
    return found[0]["mean"].numpy(), found[0]["std"].numpy()


def _trained_on_the_manifest_stats(ctx: Ctx, _: Any) -> None:
    """The run trained, and its checkpoint holds the manifest's statistics, which are the
    values' own (exactly: stored in float64 from the same streaming pass)."""
    m = json.loads((ctx.run_dir / "metrics.json").read_text())
    assert m["steps"] == 4 and m["n_train"] == N_TRAIN and m["n_test"] == N_TEST
    path = _store_of(ctx)
    stored = manifest(path)["splits"]["train"]["stats"]["all_steps"]
    mean, std = checkpoint_stats(ctx.run_dir)
    assert mean.dtype == np.float64
    np.testing.assert_array_equal(mean, stored["mean"])
    np.testing.assert_array_equal(std, stored["std"])
    true_mean, true_std = streamed(path)
    np.testing.assert_allclose(mean, true_mean, rtol=1e-12)
    np.testing.assert_allclose(std, true_std, rtol=1e-12)
    assert abs(mean[0] - 5) < 0.5 and abs(std[1] - 3) < 0.6  # the data's own numbers


def _store_of(ctx: Ctx) -> Path:
    return ctx.tmp / "store"


def _nothing_trained(ctx: Ctx) -> None:
    assert not (ctx.run_dir / "checkpoints").exists()
    assert not (ctx.run_dir / "metrics.json").exists()


def _mean_was_wrong(ctx: Ctx, _: Any) -> None:
    """Refused before any step; the edited mean was indeed not the data's."""
    _nothing_trained(ctx)
    assert manifest(_store_of(ctx))["splits"]["train"]["stats"]["all_steps"]["mean"][0] == 100
    assert abs(streamed(_store_of(ctx))[0][0] - 5) < 0.5


def _boundary_moved_passes_the_structure(ctx: Ctx, _: Any) -> None:
    """Refused before any step; unverified, the store opens with changed series (so only
    the checksum could tell): series 3 one step longer, series 4 one shorter."""
    _nothing_trained(ctx)
    lengths = _load(_store_of(ctx), "off").train.lengths
    assert [int(lengths[3]), int(lengths[4])] == [16 + 3 + 1, 16 + 4 - 1]
    assert int(lengths.sum()) == sum(16 + i % 8 for i in range(N_TRAIN))


def _edited_value_is_finite(ctx: Ctx, _: Any) -> None:
    """The edit is a plausible finite number that only the checksum catches."""
    x = _load(_store_of(ctx), "off").train.series[2]
    assert np.isfinite(x).all()
    assert x[5, 1] == np.float32(_series(N_TRAIN, 0)[2][5, 1] + 1.0)


def _refused_before_training(ctx: Ctx, _: Any) -> None:
    _nothing_trained(ctx)


def _constant_channel_kept(ctx: Ctx, stats: Any) -> None:
    """A real constant channel (std 0 in the manifest) is accepted: centred, std 1."""
    mean, std = stats
    assert manifest(_store_of(ctx))["splits"]["train"]["stats"]["all_steps"]["std"][1] == 0.0
    assert mean[1] == 2.5 and std[1] == 1.0 and abs(std[0] - 1) < 0.3


def _constant_stats(ctx: Ctx) -> Any:
    return _load(store(ctx, constant=True)).train.channel_stats()


def _dead_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def _leftovers(ctx: Ctx) -> Callable[[], Path]:
    """Folders left beside `store` by killed packs (legacy name and with this host; a live
    process's; another machine's), then a pack of `store`."""
    import os

    from src.data.store_writer import HOST

    dead = _dead_pid()
    names = {"dead_legacy": f".store.partial-{dead}", "dead_here": f".store.partial-{dead}@{HOST}",
             "alive": f".store.partial-{os.getppid()}", "elsewhere": f".store.partial-{dead}@elsewhere",
             "other_store": f".other.partial-{dead}"}
    for name in names.values():
        (ctx.tmp / name / "train").mkdir(parents=True)
        (ctx.tmp / name / "train" / "values.npy").write_bytes(b"\0" * 1000)
    ctx.leftover_names = names
    return lambda: store(ctx)


def _dead_partials_removed(ctx: Ctx, path: Path) -> None:
    names = ctx.leftover_names
    left = sorted(p.name for p in ctx.tmp.iterdir())
    assert left == sorted([names["alive"], names["elsewhere"], names["other_store"], "store"])
    s = _load(path)  # the new store is whole and verified
    assert len(s.train) == N_TRAIN
    np.testing.assert_array_equal(s.train.series[7], _series(N_TRAIN, 0)[7])


def _pack_labels(ctx: Ctx) -> Callable[[], Any]:
    from src.data.store_writer import SplitSource, write_store

    series = _series(6, 0)
    src = SplitSource(np.array([len(x) for x in series]), lambda: iter(series),
                      np.array([0, 1, 0, 7, 1, 0]), ["a", "b"], None, "six")
    return lambda: write_store(ctx.tmp / "s", {"train": src, "test": src}, CHANNELS,
                               progress=False)


def _nothing_written(ctx: Ctx, _: Any) -> None:
    assert not any(ctx.tmp.iterdir())


# ---------------------------------------------------------------- the rows

REPACK = "python -m src.data.pack <its dataset overrides> output="
STATS_NOT_DATA = ("are constant", "lower lr", "Traceback", "broadcast")

CASES: list[Case] = [
    # ------------------------------------------------ checksums (verify=full by default)
    Case("store-untouched-trains", "train", lambda c: packed_run(c), raises=None,
         check=_trained_on_the_manifest_stats),
    Case("store-manifest-mean-edited", "train",
         lambda c: packed_run(c, stats_edit("mean", 100)),
         ("packed store", "/store: the train statistics in manifest.json (all_steps mean "
          "[100, ", "do not match their checksum: the manifest was edited after packing",
          REPACK, "overwrite=true"), check=_mean_was_wrong),
    Case("store-offsets-boundary-moved", "train", lambda c: packed_run(c, move_boundary),
         ("/store: train/offsets.npy does not match its sha256 in manifest.json (its content "
          "differs, same size", REPACK), check=_boundary_moved_passes_the_structure),
    Case("store-values-edited", "api", api(lambda c: _load(store(c, edit_value))),
         ("/store: train/values.npy does not match its sha256 in manifest.json", REPACK),
         raises=_data_error(), check=_edited_value_is_finite),
    Case("store-labels-edited-in-range", "train",
         lambda c: packed_run(c, set_label("test", 2, 0)),
         ("/store: test/labels.npy does not match its sha256 in manifest.json", REPACK),
         check=_refused_before_training),
    Case("store-class-names-edited", "train",
         lambda c: packed_run(c, edit_manifest(_swap_class_names)),
         ("the description of the store in manifest.json (channels, dtype, series and step "
          "counts, class names) does not match its checksum", REPACK),
         check=_refused_before_training),
    Case("store-manifest-key-removed", "train",
         lambda c: packed_run(c, edit_manifest(lambda m: m["splits"]["test"].pop(
             "class_names")), "dataset.verify=off"),
         ("/store/manifest.json: split 'test': 'class_names' is None; expected a list",
          REPACK), check=_refused_before_training),
    Case("store-fast-catches-offsets", "train",
         lambda c: packed_run(c, move_boundary, "dataset.verify=fast"),
         ("train/offsets.npy does not match its sha256",), check=_refused_before_training),
    Case("store-fast-values-extended", "api",
         api(lambda c: _load(store(c, _append_bytes), "fast")),
         ("train/values.npy has ", "bytes; the pack wrote ", "cut or extended after packing"),
         raises=_data_error()),
    Case("store-v2-without-checksums", "api",
         api(lambda c: _load(store(c, edit_manifest(lambda m: m.pop("checksums"))))),
         ("/store: manifest.json (version 2) has no checksums;", REPACK),
         raises=_data_error()),
    Case("store-v1-no-checksums-warned", "train",
         lambda c: packed_run(c, edit_manifest(as_version_1)), raises=None,
         warns="format version 1 has no checksums, so its files and statistics are not "
               "verified; pack the data again", check=_trained_on_the_manifest_stats),
    Case("store-verify-junk", "train", lambda c: packed_run(c, None, "dataset.verify=junk"),
         ("dataset.verify='junk': choose full, fast, off",), check=_refused_before_training),
    # ------------------------------------------------ label codes
    Case("store-label-code-7-of-2-classes", "train",
         lambda c: packed_run(c, set_label("train", 3, 7), classes=("a", "b")),
         ("/store/train/labels.npy: split train, series 3 has label code 7, but the manifest "
          "names 2 classes (codes 0 to 1; 1 series out of range)", REPACK),
         forbid=("sha256",), check=_refused_before_training),
    Case("store-label-code-minus-1", "api",
         api(lambda c: _load(store(c, set_label("test", 0, -1)), "off")),
         ("/store/test/labels.npy: split test, series 0 has label code -1, but the manifest "
          "names 3 classes (codes 0 to 2",), raises=_data_error()),
    Case("store-labels-missing-labelled", "train", lambda c: packed_run(c, _drop_labels),
         ("/store/train/labels.npy not found, but manifest.json says split train is labelled: "
          "the packed store at", "is incomplete", REPACK),
         forbid=("unlabelled",), check=_refused_before_training),
    Case("store-labels-of-unlabelled-split", "api",
         api(lambda c: _load(store(c, _labels_of_unlabelled))),
         ("/store/test/labels.npy: the manifest says split test is unlabelled, but the file "
          "is there",), raises=_data_error()),
    Case("store-pack-label-code-out-of-range", "api", _pack_labels,
         ("six: series 3 has label code 7; there are 2 class names (codes 0 to 1)",),
         raises=_data_error(), check=_nothing_written),
    # ------------------------------------------------ the statistics' own sanity check
    Case("store-stats-std-0", "train",
         lambda c: packed_run(c, stats_edit("std", 0.0), "dataset.verify=off"),
         ("/store/manifest.json: the train std of channel 0 is 0.0 (all_steps statistics), "
          "but series 0 varies in that channel (from ", "; the stored mean is 4.9", REPACK),
         forbid=STATS_NOT_DATA, check=_refused_before_training),
    Case("store-stats-std-negative", "train",
         lambda c: packed_run(c, stats_edit("std", -1.5)),
         ("/store/manifest.json: the train std of channel 0 is -1.5 (all_steps statistics), "
          "negative", REPACK), forbid=STATS_NOT_DATA, check=_refused_before_training),
    Case("store-stats-std-nan", "api", api(lambda c: _load(store(c, stats_edit("std", float(
        "nan"))))), ("/store/manifest.json: the train std of channel 0 is nan (all_steps "
                     "statistics), not a finite number",), raises=_data_error()),
    Case("store-stats-mean-text", "api", api(lambda c: _load(store(c, stats_edit(
        "mean", "5.0")))), ("the train mean of channel 0 is '5.0' (all_steps statistics), "
                            "not a finite number",), raises=_data_error()),
    Case("store-stats-mean-short", "train",
         lambda c: packed_run(c, stats_edit("mean", [5.0])),
         ("/store/manifest.json: the train mean (all_steps statistics) has 1 values; the "
          "store has 2 channels", REPACK), forbid=STATS_NOT_DATA,
         check=_refused_before_training),
    Case("store-stats-std-long", "api", api(lambda c: _load(store(c, stats_edit(
        "std", [1.0, 3.0, 1.0])), "off")),
         ("the train std (all_steps statistics) has 3 values; the store has 2 channels",),
         raises=_data_error()),
    Case("store-stats-real-constant-channel", "api", api(_constant_stats), raises=None,
         warns="channels [1] are constant in the train set", check=_constant_channel_kept),
    # ------------------------------------------------ killed packs
    Case("store-pack-removes-dead-partials", "api", _leftovers, raises=None,
         warns="removed 2 folder(s) left by killed packs beside", check=_dead_partials_removed),
]
