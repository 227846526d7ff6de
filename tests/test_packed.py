"""Issue 18: the packed out-of-core store (src.data.pack, src.data.packed, dataset=packed)
gives what the in-memory path gives, reading only what it needs."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from src.data.pack import pack
from src.data.packed import MANIFEST, PackedSeries, load_packed, stream_stats
from src.data.series import DataError, SeriesSet
from src.data.standardise import channel_stats
from src.data.store_writer import SplitSource, write_store
from src.io.commands import python
from tests.conftest import REPO, compose_cfg

SMALL = ["model.encoder.depth=2", "model.encoder.channels=8", "model.encoder.reduced_size=8",
         "model.encoder.out_dim=4", "callbacks.clusterability.every_n_epochs=0", "threads=1"]
# dataset=packed takes the source dataset's settings (batch 8 and nominal class standing for
# basicmotions, where packed.yaml's defaults are 16 and none) from the store (issue 32): no
# override repeats them here.


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def bm_store(tmp_path_factory):
    """BasicMotions (float64 as aeon gives it) packed exactly (dtype=float64), by the CLI's
    function."""
    out = tmp_path_factory.mktemp("packed") / "bm"
    store, command = pack(["dataset=basicmotions", f"output={out}", "dtype=float64",
                           "progress=false"])
    assert command == (f"{python()} -m src.train dataset=packed dataset.path={out}\n"
                       "(dataset=packed takes the store's settings batch_size=8, "
                       "eval_batch_size=256, standardise=true, eval.nominal_class=standing, "
                       "eval.classify=true, eval.cv10=false)")
    return store


def _ragged(seed: int = 0, n: int = 30, c: int = 3, dtype=np.float32, zero_tail: bool = False
            ) -> SeriesSet:
    rng = np.random.default_rng(seed)
    series = []
    for t in rng.integers(5, 40, n):
        x = (rng.standard_normal((int(t), c)) * [1.0, 10.0, 0.1][:c] + 3).astype(dtype)
        if zero_tail:
            x[int(t) - int(rng.integers(0, 4)):] = 0  # end padding of 0-3 steps
        series.append(x)
    return SeriesSet(series, rng.integers(0, 3, n), ["a", "b", "c"], source="ragged",
                     names=[f"run_{i}.csv" for i in range(n)])


def _write(tmp_path, train: SeriesSet, test: SeriesSet | None = None, **kwargs):
    return write_store(tmp_path / "store", {"train": SplitSource.of(train),
                                            "test": SplitSource.of(test or train)},
                       train.n_channels, progress=False, **kwargs)


def test_round_trip_keeps_every_value_label_and_name(tmp_path, bm_store):
    from src.data.aeon_bundled import load_aeon

    loaded = load_aeon("BasicMotions")
    packed = load_packed(bm_store)
    for mine, theirs in ((packed.train, loaded.train), (packed.test, loaded.test)):
        assert len(mine) == len(theirs) == 40 and mine.dtype == np.float64
        assert all(np.array_equal(a, b) for a, b in zip(mine.series, theirs.series, strict=True))
        assert np.array_equal(mine.labels, theirs.labels) and mine.class_names == theirs.class_names
    s = _ragged()
    store = load_packed(_write(tmp_path, s))
    assert store.train.dtype == np.float32 and np.array_equal(store.train.lengths, s.lengths)
    assert all(np.array_equal(a, b) and a.dtype == np.float32
               for a, b in zip(store.train.series, s.series, strict=True))
    assert list(store.train.names) == s.names and store.train.name(7) == "run_7.csv"
    assert np.array_equal(store.train.labels, s.labels)
    both = store.train.series + store.test.series  # what DTW-1NN's 10-fold CV concatenates
    assert len(both) == 60 and np.array_equal(both[31], s.series[1])
    # A view of rows: lazy, same numbers; pickled (DataLoader workers) without its data.
    view = store.train.take([4, 2])
    assert np.array_equal(view.series[1], s.series[2]) and view.name(0) == "run_4.csv"
    assert view.labels.tolist() == s.labels[[4, 2]].tolist()
    copy = pickle.loads(pickle.dumps(view))
    assert len(pickle.dumps(view)) < 2000 and np.array_equal(copy.series[0], s.series[4])
    # float64 input packed as float32 says so.
    with pytest.warns(UserWarning, match=r"values were rounded to float32 \(largest relative"):
        write_store(tmp_path / "f32", {k: SplitSource.of(_ragged(dtype=np.float64))
                                       for k in ("train", "test")}, 3, progress=False)


def test_a_non_finite_value_gets_the_in_memory_error(tmp_path):
    rng = np.random.default_rng(1)
    series = [rng.standard_normal((6, 2)).astype(np.float32) for _ in range(3)]
    series[1][4, 1] = np.nan
    with pytest.raises(DataError) as in_memory:
        SeriesSet(series, None, [], source="fleet", names=["a", "b", "c"])
    src = SplitSource(np.array([6, 6, 6]), lambda: iter(series), None, [], ["a", "b", "c"],
                      "fleet")
    with pytest.raises(DataError) as packed:
        write_store(tmp_path / "s", {"train": src, "test": src}, 2, progress=False)
    assert str(packed.value) == str(in_memory.value) == (
        "fleet: series b holds a non-finite value nan at step 4, channel 1 (trailing NaN "
        "padding is removed by the loaders; NaN inside a series is refused)")
    assert not any(tmp_path.iterdir())  # nothing left behind, not even the partial folder
    # A store corrupted after packing is refused when the series is read, never passed on.
    series[1][4, 1] = 0.5
    store = write_store(tmp_path / "s", {"train": src, "test": src}, 2, progress=False)
    values = np.load(store / "train" / "values.npy", mmap_mode="r+")
    values[6 + 2, 0] = np.inf
    values.flush()
    del values
    with pytest.raises(DataError, match=r"train/values.npy does not match its sha256"):
        load_packed(store)  # the default verify=full sees it when the store is opened
    # unverified (verify=off, or fast when the edit lies outside its sample): the read does
    with pytest.raises(DataError, match=r"series b holds a non-finite value inf at step 2, "
                                         r"channel 0 \(.*values.npy is corrupt"):
        load_packed(store, verify="off").train.series[1]


def test_pack_is_atomic_and_never_replaces_data_it_did_not_write(tmp_path):
    s = _ragged()
    store = _write(tmp_path, s)
    with pytest.raises(DataError, match="exists and is not empty; pass overwrite=true"):
        _write(tmp_path, s)
    other = _ragged(seed=5, n=12)
    _write(tmp_path, other, overwrite=True)
    assert len(load_packed(store).train) == 12
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(DataError, match="without manifest.json: not a packed store"):
        write_store(tmp_path / "mine", {k: SplitSource.of(s) for k in ("train", "test")}, 3,
                    overwrite=True, progress=False)

    def killed():  # the process dies half way through the values
        yield s.series[0]
        raise KeyboardInterrupt

    src = SplitSource(s.lengths, killed, None, [], None, "ragged")
    with pytest.raises(KeyboardInterrupt):
        write_store(store, {"train": src, "test": src}, 3, overwrite=True, progress=False)
    assert len(load_packed(store).train) == 12  # the previous store, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine", "store"]


@pytest.mark.parametrize("zero_padding", [False, True])
def test_streaming_statistics_equal_channel_stats(tmp_path, zero_padding):
    for dtype in (np.float32, np.float64):
        s = _ragged(seed=3, n=200, dtype=dtype, zero_tail=zero_padding)
        store = _write(tmp_path / np.dtype(dtype).name, s, zero_padding=zero_padding,
                       dtype=np.dtype(dtype).name)
        train = load_packed(store).train
        mean, std = channel_stats(s, zero_padding)
        for chunk in (7, 50, 1 << 20):  # a chunk of one series, of a few, of everything
            m, d, count = stream_stats(train.values, train.offsets, zero_padding, chunk)
            np.testing.assert_allclose(m, mean, rtol=1e-12, atol=0)
            np.testing.assert_allclose(d, std, rtol=1e-12, atol=0)
        assert count == (sum(int(np.flatnonzero((x != 0).any(1))[-1]) + 1 for x in s.series)
                         if zero_padding else int(s.lengths.sum()))
        stored = train.channel_stats(zero_padding)  # from the manifest: no pass at all
        streamed = train.channel_stats(zero_padding, use_manifest=False)
        assert all(np.array_equal(a, b) for a, b in zip(stored, streamed, strict=True))
    with pytest.warns(UserWarning, match=r"channels \[1\] are constant"):
        const = SeriesSet([np.c_[np.arange(4.0), np.ones(4)]] * 3, None, [], source="c")
        load_packed(_write(tmp_path / "const", const)).train.channel_stats(use_manifest=False)


def _datamodules(store, overrides: list[str] = ()):
    from src.run.build import build_datamodule

    memory = build_datamodule(compose_cfg(["paths.output_dir=unused", *SMALL, *overrides]))
    packed = build_datamodule(compose_cfg(["paths.output_dir=unused", *SMALL, *overrides,
                                           "dataset=packed", f"dataset.path={store}"]))
    return memory, packed


def _tensors(obj) -> list[torch.Tensor]:
    if isinstance(obj, torch.Tensor):
        return [obj]
    if hasattr(obj, "__dataclass_fields__"):
        return [t for k in obj.__dataclass_fields__ for t in _tensors(getattr(obj, k))]
    return []


@pytest.mark.parametrize("model", ["tsrep", "tloss"])  # tloss: negatives read from the pool
def test_packed_datamodule_gives_the_in_memory_batches_and_views(bm_store, model):
    memory, packed = _datamodules(bm_store, [f"model={model}"])
    assert isinstance(packed.train_set, PackedSeries)
    assert np.array_equal(memory.mean, packed.mean) and np.array_equal(memory.std, packed.std)
    for a, b in zip(memory.train_set.series, packed.train_set.series, strict=True):
        assert a.dtype == b.dtype == np.float32 and np.array_equal(a, b)
    for epoch in (0, 3):
        for dm in (memory, packed):
            loader = dm.train_dataloader()
            loader.batch_sampler.set_epoch(epoch)
            dm.first = [b for _, b in zip(range(3), loader, strict=False)]
        for a, b in zip(memory.first, packed.first, strict=True):
            ta, tb = _tensors(a), _tensors(b)
            assert len(ta) == len(tb) >= 5
            assert all(torch.equal(x, y) for x, y in zip(ta, tb, strict=True))


def _fit(overrides: list[str], steps: int):
    """A seeded run of `steps` steps (src.run.build's path) -> (system, datamodule, losses)."""
    import lightning as L

    from src.run.build import build_datamodule, build_system, seed_run

    class Losses(L.Callback):
        def __init__(self):
            self.losses: list[float] = []

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            self.losses.append(float(outputs["loss"]))

    cfg = compose_cfg(["paths.output_dir=unused", *SMALL, *overrides])
    seed_run(cfg)
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)
    record = Losses()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the NN positive never starts in 3 steps: said
        L.Trainer(max_steps=steps, max_epochs=-1, logger=False, enable_progress_bar=False,
                  enable_checkpointing=False, enable_model_summary=False, callbacks=[record],
                  num_sanity_val_steps=0, limit_val_batches=0).fit(system, datamodule=dm)
    return system, dm, record.losses


def test_three_training_steps_end_with_the_same_weights(bm_store):
    memory, _, losses = _fit([], steps=3)
    packed, dm, packed_losses = _fit(["dataset=packed", f"dataset.path={bm_store}"], steps=3)
    assert isinstance(dm.train_set, PackedSeries)
    assert len(losses) == 3 and losses == packed_losses
    a, b = memory.state_dict(), packed.state_dict()
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    moved = _fit(["seed=1"], steps=3)[0].state_dict()  # the test can fail
    assert not all(torch.equal(a[k], moved[k]) for k in a)


def test_encoding_reads_one_batch_at_a_time(bm_store, monkeypatch):
    from src.models.represent import encode_set
    from src.systems.base import RepresentationSystem  # noqa: F401  (import cost outside)

    memory, packed = _datamodules(bm_store)
    torch.manual_seed(0)
    from src.models.encoder import CausalCNNEncoder

    enc = CausalCNNEncoder(6, channels=8, depth=2, reduced_size=8, out_dim=4, kernel_size=3,
                           negative_slope=0.01)
    reads: list[int] = []
    calls: list[int] = []
    read = PackedSeries.read
    monkeypatch.setattr(PackedSeries, "read", lambda self, i: reads.append(i) or read(self, i))
    forward = enc.forward
    monkeypatch.setattr(enc, "forward", lambda *a: calls.append(len(reads)) or forward(*a))
    for split in ("train_set", "test_set"):
        expected = encode_set(enc, getattr(memory, split), 16)
        reads.clear(), calls.clear()
        np.testing.assert_array_equal(encode_set(enc, getattr(packed, split), 16), expected)
        # series read when each batch is encoded: one batch of 16 more each time
        assert calls == [16, 32, 40] and sorted(reads) == list(range(40))
    # values read with pread, never mapped: the process holds no page of them
    assert f"{bm_store}/train/values.npy" not in Path("/proc/self/maps").read_text()


def test_each_rank_reads_only_its_shard(bm_store, monkeypatch):
    from types import SimpleNamespace

    from src.run.build import build_datamodule

    reads: list[int] = []
    read = PackedSeries.read
    monkeypatch.setattr(PackedSeries, "read",
                        lambda self, i: reads.append(self.row(i)) or read(self, i))
    cfg = compose_cfg(["paths.output_dir=unused", *SMALL, "dataset=packed",
                       f"dataset.path={bm_store}"])
    dm = build_datamodule(cfg)
    assert reads == []  # the statistics come from the manifest: setup reads no series
    seen = {}
    for rank in (0, 1):
        dm.trainer = SimpleNamespace(global_rank=rank, world_size=2, global_step=0)
        loader = dm.train_dataloader()
        loader.batch_sampler.set_epoch(2)
        reads.clear()
        expected = [i for batch in loader.batch_sampler for _, _, i in batch]
        batches = list(loader)
        pool = {int(i) for b in batches for i in b.batch.index}
        seen[rank] = set(reads)
        assert pool == set(expected) and len(expected) == 16  # 2 batches of 8 per rank
        assert seen[rank] == pool  # it read its own batches' series, nothing else
    assert not seen[0] & seen[1]


@pytest.mark.slow  # two processes importing torch on 2 shared cores: 27-57 s here
def test_train_cli_under_ddp_on_a_packed_store_keeps_the_single_process_bank(
        tmp_path, bm_store):
    from src.models.represent import encode_set
    from src.run.build import build_datamodule, build_system

    run = tmp_path / "ddp"
    # 2 ranks x batch 8 -> 2 steps per epoch; 4 steps end on an epoch end (bank refreshed).
    res = subprocess.run(
        [sys.executable, "-m", "src.train", "dataset=packed", f"dataset.path={bm_store}",
         *SMALL, "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2",
         "trainer.max_steps=4", "model.bank.mode=epoch", "model.bank.warmup_epochs=1",
         "eval.after_train=false", f"hydra.run.dir={run}"],
        cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["steps"] == 4 and metrics["epochs"] == 2 and metrics["dataset"] == "packed"
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    cfg = compose_cfg(["paths.output_dir=unused", *SMALL, "model.bank.mode=epoch"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dm = build_datamodule(cfg)  # the in-memory BasicMotions
        system = build_system(cfg, dm)
    system.load_state_dict(ckpt["state_dict"])
    single = encode_set(system.encoder, dm.train_set, 64)
    assert bool(system.bank.filled.all())
    torch.testing.assert_close(system.bank.values, torch.from_numpy(single), rtol=1e-5,
                               atol=1e-5)


# ---------------------------------------------------------------- issue 31: integrity


def test_the_verify_default_is_one_value():
    from omegaconf import OmegaConf

    from src.data.checksums import VERIFY_DEFAULT, VERIFY_MODES

    packed = OmegaConf.load(REPO / "conf" / "dataset" / "packed.yaml")
    assert packed.verify == VERIFY_DEFAULT == "full" and VERIFY_DEFAULT in VERIFY_MODES
    assert compose_cfg(["dataset=packed", "dataset.path=x"]).dataset.loader.verify == "full"


def test_streaming_hash_and_sample_are_fixed_by_the_bytes(tmp_path):
    import hashlib

    from src.data import checksums

    data = np.random.default_rng(0).bytes(5 * (1 << 20) + 123)  # above the sample's 4 MiB
    f = tmp_path / "values.npy"
    f.write_bytes(data)
    whole = hashlib.sha256(data).hexdigest()
    assert all(checksums.file_sha256(f, chunk) == whole for chunk in (7, 4096, 1 << 23))
    pos = checksums.sample_positions(len(data))
    assert len(pos) == checksums.SAMPLE_BLOCKS and pos[0] == 0
    assert pos[-1] == len(data) - checksums.SAMPLE_BYTES and pos == sorted(pos)
    expected = hashlib.sha256(len(data).to_bytes(8, "little") + b"".join(
        data[p:p + checksums.SAMPLE_BYTES] for p in pos)).hexdigest()
    assert checksums.sample_sha256(f) == expected
    assert checksums.sample_positions(checksums.SAMPLE_BLOCKS * checksums.SAMPLE_BYTES) == []


def _big(tmp_path) -> Path:
    """A store whose train values (600 x 1000 x 2 float32: 4.6 MiB) exceed fast's sample."""
    rng = np.random.default_rng(2)
    s = SeriesSet([rng.standard_normal((1000, 2)).astype(np.float32) for _ in range(600)],
                  np.arange(600) % 2, ["a", "b"], source="big")
    return _write(tmp_path, s, test=_ragged(c=2))


def _poke(store: Path, byte: int) -> None:
    """Flip one byte of train/values.npy in place (a finite float32 stays finite: low byte)."""
    f = store / "train" / "values.npy"
    with open(f, "r+b") as fh:
        fh.seek(byte)
        old = fh.read(1)
        fh.seek(byte)
        fh.write(bytes([old[0] ^ 1]))


def test_full_fast_and_off_catch_what_they_document(tmp_path):
    from src.data import checksums

    store = _big(tmp_path)
    size = (store / "train" / "values.npy").stat().st_size
    for mode in ("full", "fast", "off"):
        assert len(load_packed(store, mode).train) == 600
    pos = checksums.sample_positions(size)
    inside = pos[500] + 8 - (pos[500] + 8) % 4  # the low byte of a value in block 500
    outside = next(p + checksums.SAMPLE_BYTES + 4 for p, q in zip(pos, pos[1:], strict=False)
                   if q - p > checksums.SAMPLE_BYTES + 8 and p > 128)
    _poke(store, outside)
    load_packed(store, "fast")  # fast misses an in-place edit outside its sample (documented)
    load_packed(store, "off")
    with pytest.raises(DataError, match=r"train/values.npy does not match its sha256 in "
                                        r"manifest.json \(its content differs"):
        load_packed(store, "full")
    _poke(store, outside)  # back as packed
    load_packed(store, "full")
    _poke(store, inside)
    with pytest.raises(DataError, match=r"train/values.npy does not match its sha256 .*a "
                                        r"sample of its bytes differs"):
        load_packed(store, "fast")
    _poke(store, inside)
    # fast hashes the small files whole: a label edited anywhere is caught
    labels = np.load(store / "train" / "labels.npy")
    labels[377] = 1 - labels[377]
    np.save(store / "train" / "labels.npy", labels)
    with pytest.raises(DataError, match="train/labels.npy does not match its sha256"):
        load_packed(store, "fast")
    with pytest.raises(DataError, match=r"dataset.verify='quick': choose full, fast, off"):
        load_packed(store, "quick")


def test_a_manifest_edit_is_repaired_by_repacking_the_values(tmp_path):
    """The hint of the error works: a store whose statistics were edited, repacked from its
    own values (dataset=packed dataset.verify=off), gets the statistics the pack computed."""
    s = _ragged(seed=4)
    store = _write(tmp_path, s)
    good = json.loads((store / "manifest.json").read_text())
    edited = json.loads((store / "manifest.json").read_text())
    edited["splits"]["train"]["stats"]["all_steps"]["mean"][0] = 100.0
    (store / "manifest.json").write_text(json.dumps(edited))
    with pytest.raises(DataError, match="the train statistics in manifest.json .*mean "
                                        r"\[100, .* do not match their checksum"):
        load_packed(store)
    out, _ = pack(["dataset=packed", f"dataset.path={store}", "dataset.verify=off",
                   f"output={tmp_path / 'again'}", "progress=false"])
    again = json.loads((out / "manifest.json").read_text())
    assert again["splits"]["train"]["stats"] == good["splits"]["train"]["stats"]
    assert (again["checksums"]["files"]["train/values.npy"]
            == good["checksums"]["files"]["train/values.npy"])  # the same bytes
    assert len(load_packed(out).train) == len(s)


def test_stale_folders_of_killed_packs(tmp_path):
    from src.data.store_writer import HOST, _process_gone, leftovers, remove_stale

    zombie = subprocess.Popen(["true"])  # ended, not reaped: a zombie is gone too
    for _ in range(200):
        if Path(f"/proc/{zombie.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
            break
        time.sleep(0.01)
    assert _process_gone(zombie.pid) and not _process_gone(os.getpid())
    zombie.wait()
    out = tmp_path / "store"
    old = tmp_path / f".store.old-{zombie.pid}@{HOST}"
    old.mkdir()
    (old / MANIFEST).write_text("{}")
    with pytest.warns(UserWarning, match=r"kept .*\.store\.old-.*: the store a killed "
                                         r"overwrite was replacing \(move it back to"):
        assert remove_stale(out) == []  # the only copy of the previous store: kept
    assert old.is_dir()
    with pytest.warns(UserWarning, match=r"removed 1 folder\(s\) left by killed packs beside "
                                         r".*store \(\.store\.old-"):
        _write(tmp_path, _ragged())  # the store is whole again: the old copy can go
    assert not old.exists() and leftovers(out) == []


def test_the_verify_command_checks_a_store_as_training_opens_it(tmp_path, capsys):
    from src.data.verify import main

    store = _write(tmp_path, _ragged())
    for mode in ("full", "fast", "off"):
        main([f"path={store}", f"verify={mode}", "cold=true"])
        line = capsys.readouterr().out
        assert line.startswith(f"verified {store} (verify={mode}, cold cache): 30 train and "
                               "30 test series, ") and " MiB hashed in " in line
    offsets = np.load(store / "test" / "offsets.npy")
    offsets[10] -= 1
    np.save(store / "test" / "offsets.npy", offsets)
    with pytest.raises(SystemExit, match=r"^error: packed store .*: test/offsets.npy does not "
                                         r"match its sha256"):
        main([f"path={store}"])
    main([f"path={store}", "verify=off"])  # off: the moved boundary passes (documented)
