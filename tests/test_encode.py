"""src.encode: encoding new data with a finished run, standardised with its stored statistics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from src.data.series import SeriesSet
from src.data.standardise import standardise
from src.encode import main
from src.models.represent import encode_series, encode_set

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def reference(trained_run):
    """(raw BasicMotions test series, training-pipeline encoder, train mean, train std)."""
    from src.run.load import load_run

    _, system, dm = load_run(trained_run)
    from src.data.aeon_bundled import load_aeon

    raw = load_aeon("BasicMotions").test
    return raw.series, system.encoder, dm.mean, dm.std


def _expected(reference, series: list[np.ndarray]) -> np.ndarray:
    _, encoder, mean, std = reference
    s = standardise(SeriesSet(series, None, [], "ref"), mean, std)
    return encode_set(encoder, s, 64)


def _ragged(series: list[np.ndarray], seed: int = 0) -> list[np.ndarray]:
    lengths = np.random.default_rng(seed).integers(3, 101, size=len(series))
    return [x[:t] for x, t in zip(series, lengths, strict=True)]


def test_cli_npz_varying_length_to_npy_matches_the_training_pipeline(trained_run, reference,
                                                                     tmp_path, capsys):
    series = _ragged(reference[0][:12])
    data = np.full((len(series), 100, 6), np.nan, dtype=np.float32)  # NaN end padding
    for i, x in enumerate(series):
        data[i, :len(x)] = x
    np.savez(tmp_path / "new.npz", data=data)
    out = tmp_path / "z.npy"
    capsys.readouterr()
    main([f"run_dir={trained_run}", f"input={tmp_path / 'new.npz'}", f"output={out}",
          "threads=1"])  # the command line's main, in this process
    assert "encoded 12 series (6 channels, lengths" in capsys.readouterr().out
    z = np.load(out)
    assert z.shape == (12, 4) and z.dtype == np.float32
    np.testing.assert_allclose(z, _expected(reference, series), atol=1e-6)


def test_statistics_come_from_the_checkpoint_not_the_input(trained_run, reference, tmp_path):
    # Recomputing statistics on the input would change a subset's representations.
    series = reference[0]
    np.savez(tmp_path / "all.npz", data=np.stack(series))
    np.savez(tmp_path / "few.npz", data=np.stack(series[:3]))
    for name in ("all", "few"):
        main([f"run_dir={trained_run}", f"input={tmp_path / name}.npz",
              f"output={tmp_path / name}.npy", "progress=false"])
    z_all, z_few = np.load(tmp_path / "all.npy"), np.load(tmp_path / "few.npy")
    np.testing.assert_allclose(z_few, z_all[:3], atol=1e-6)
    np.testing.assert_allclose(z_all, _expected(reference, series), atol=1e-6)


def _csv_folder(root: Path, series: list[np.ndarray]) -> list[str]:
    names = []
    for i, x in enumerate(series):
        sub = root / ("walk" if i % 2 else "run")
        sub.mkdir(parents=True, exist_ok=True)
        df = pd.DataFrame(x, columns=[f"ch{j}" for j in range(x.shape[1])])
        df.insert(0, "time", np.arange(len(x)) * 0.01)  # dropped, as dataset=folder does
        df.to_csv(sub / f"s{i:02d}.csv", index=False)
        names.append(f"{sub.name}/s{i:02d}.csv")
    return sorted(names)


def test_csv_folder_per_timestep_parquet(trained_run, reference, tmp_path):
    series = _ragged(reference[0][:6], seed=1)
    names = _csv_folder(tmp_path / "logs", series)
    out = tmp_path / "steps.parquet"
    main([f"run_dir={trained_run}", f"input={tmp_path / 'logs'}", f"output={out}",
          "per_timestep=true"])
    table = pd.read_parquet(out)
    assert list(table.columns[:3]) == ["series", "step", "z0"] and table.shape[1] == 2 + 4
    assert list(dict.fromkeys(table.series)) == names  # input order: sorted paths
    by_name = {f"{'walk' if i % 2 else 'run'}/s{i:02d}.csv": x for i, x in enumerate(series)}
    ordered = [by_name[n] for n in names]
    assert table.groupby("series", sort=False).size().tolist() == [len(x) for x in ordered]
    # The last step's representation is the instance representation.
    last = table.groupby("series", sort=False).tail(1).filter(like="z").to_numpy()
    np.testing.assert_allclose(last, _expected(reference, ordered), atol=1e-5)


def test_per_timestep_npy_is_nan_padded(trained_run, reference, tmp_path):
    series = _ragged(reference[0][:5], seed=2)
    data = np.full((5, 100, 6), np.nan)
    for i, x in enumerate(series):
        data[i, :len(x)] = x
    np.savez(tmp_path / "x.npz", data=data)
    main([f"run_dir={trained_run}", f"input={tmp_path / 'x.npz'}", f"output={tmp_path}/p.npy",
          "per_timestep=true", "batch_size=2"])
    z = np.load(tmp_path / "p.npy")
    lengths = [len(x) for x in series]
    assert z.shape == (5, max(lengths), 4)
    for i, t in enumerate(lengths):
        assert np.isfinite(z[i, :t]).all() and np.isnan(z[i, t:]).all()
    np.testing.assert_allclose(z[np.arange(5), np.array(lengths) - 1],
                               _expected(reference, series), atol=1e-5)


def _fails(argv: list[str], *needles: str) -> None:
    with pytest.raises(SystemExit) as e:
        main(argv)
    message = str(e.value)
    assert message.startswith("error:") and all(n in message for n in needles), message


def test_clear_errors(trained_run, reference, tmp_path):
    run = f"run_dir={trained_run}"
    logs = tmp_path / "logs"
    _csv_folder(logs, reference[0][:2])
    bad = logs / "run" / "wide.csv"
    pd.DataFrame(np.zeros((10, 5)), columns=list("abcde")).to_csv(bad, index=False)
    _fails([run, f"input={logs}", f"output={tmp_path}/z.npy"], str(bad), "5 channels",
           "trained on 6")
    bad.unlink()
    hole = pd.DataFrame(reference[0][0][:20], columns=[f"ch{j}" for j in range(6)])
    hole.iloc[4, 2] = np.nan
    hole.to_csv(logs / "walk" / "hole.csv", index=False)
    _fails([run, f"input={logs}", f"output={tmp_path}/z.npy"], "walk/hole.csv", "step 4",
           "channel 2")
    np.savez(tmp_path / "c3.npz", data=np.zeros((4, 10, 3)))
    _fails([run, f"input={tmp_path}/c3.npz", f"output={tmp_path}/z.npy"], "c3.npz",
           "3 channels")
    _fails([run, f"input={tmp_path}/none.npz", f"output={tmp_path}/z.npy"], "none.npz",
           "not found")
    _fails([run, f"input={tmp_path}/c3.npz", f"output={tmp_path}/z.csv"], ".npy or .parquet")
    _fails([run, f"input={tmp_path}/c3.npz", f"output={tmp_path}/z.npy", "batchsize=3"],
           "unknown keys ['batchsize']")
    _fails([run, f"output={tmp_path}/z.npy"], "missing input=...")
    _fails([f"run_dir={tmp_path}", f"input={tmp_path}/c3.npz", f"output={tmp_path}/z.npy"],
           "config.yaml not found")


def test_encode_series_matches_encode_set_and_shows_progress(small_encoder, capsys):
    rng = np.random.default_rng(0)
    s = SeriesSet([rng.normal(size=(t, 3)) for t in rng.integers(1, 40, size=9)], None, [], "r")
    z = encode_series(small_encoder, s, batch_size=4, progress=True)
    assert "encode" in capsys.readouterr().err  # a bar for more than one batch
    np.testing.assert_array_equal(z, encode_set(small_encoder, s, 4))
    steps = encode_series(small_encoder, s, batch_size=3, per_timestep=True)
    assert [x.shape for x in steps] == [(t, 5) for t in s.lengths]
    with torch.no_grad():
        for x, zi, full in zip(s.series, z, steps, strict=True):
            alone = small_encoder.per_timestep(torch.from_numpy(x)[None])[0].numpy()
            np.testing.assert_allclose(full, alone, atol=1e-6)
            np.testing.assert_allclose(full[-1], zi, atol=1e-6)


# ------------------------------------------------ columns by name (issue 31)

CH = [f"ch{j}" for j in range(6)]
SHUFFLED = ["ch3", "ch0", "ch5", "ch1", "ch4", "ch2"]


def _with_names(run: Path, tmp_path: Path, names: list[str] | None) -> Path:
    """A copy of `run` whose checkpoint records the channel `names` (as a run trained on
    CSV/Parquet files does), or records none (a run that predates them)."""
    import shutil

    copy = tmp_path / "named"
    shutil.copytree(run, copy)
    ckpt = copy / "checkpoints" / "last.ckpt"
    state = torch.load(ckpt, weights_only=True)
    state["SeriesDataModule"]["channel_names"] = names
    torch.save(state, ckpt)
    return copy


def _csv_files(root: Path, series: list[np.ndarray], columns: list[str]) -> Path:
    """root/s<i>.csv: time plus the channels of each series under CH, in `columns` order."""
    root.mkdir(parents=True)
    for i, x in enumerate(series):
        df = pd.DataFrame(x, columns=CH)[columns]
        df.insert(0, "time", np.arange(len(x)) * 0.01)
        df.to_csv(root / f"s{i}.csv", index=False)
    return root


def test_columns_are_selected_by_the_names_the_checkpoint_records(trained_run, reference,
                                                                  tmp_path):
    run = _with_names(trained_run, tmp_path, CH)
    series = _ragged(reference[0][:4], seed=3)
    for name, cols in (("in_order", CH), ("shuffled", SHUFFLED)):
        main([f"run_dir={run}", f"input={_csv_files(tmp_path / name, series, cols)}",
              f"output={tmp_path / name}.npy", "progress=false"])
    z, z_shuffled = np.load(tmp_path / "in_order.npy"), np.load(tmp_path / "shuffled.npy")
    np.testing.assert_array_equal(z_shuffled, z)  # the same data: float32 exactness
    np.testing.assert_allclose(z, _expected(reference, series), atol=1e-6)
    # The explicit override feeds the file's columns in the order given: by position here.
    main([f"run_dir={run}", f"input={tmp_path / 'shuffled'}", f"output={tmp_path}/p.npy",
          "progress=false", f"columns=[{','.join(SHUFFLED)}]"])
    assert np.abs(np.load(tmp_path / "p.npy") - z).max() > 1e-3


def test_renamed_or_extra_columns_are_refused_naming_both(trained_run, reference, tmp_path):
    run = f"run_dir={_with_names(trained_run, tmp_path, CH)}"
    series = reference[0][:2]
    renamed = _csv_files(tmp_path / "renamed", series, CH)
    for f in renamed.glob("*.csv"):
        f.write_text(f.read_text().replace("ch5", "ch9", 1))
    _fails([run, f"input={renamed}", f"output={tmp_path}/z.npy"], "renamed/s0.csv: columns",
           f"do not match the run's channels {CH}", "missing ['ch5']",
           "not in the run: ['ch9']")
    extra = _csv_files(tmp_path / "extra", series, CH)
    for f in extra.glob("*.csv"):
        pd.read_csv(f).assign(ch6=1.0).to_csv(f, index=False)
    _fails([run, f"input={extra}", f"output={tmp_path}/z.npy"], "not in the run: ['ch6']")
    assert not (tmp_path / "z.npy").exists()
    _fails([run, f"input={extra}", f"output={tmp_path}/z.npy", "columns=ch0"],
           "columns='ch0': must be a list")


def test_read_input_selects_by_name_and_allows_extras_after_a_selection(tmp_path):
    from src.data.series import DataError
    from src.encode import read_input

    (tmp_path / "s.csv").write_text("time,a,b,c\n0,1,2,3\n1,4,5,6\n")
    s = read_input(tmp_path / "s.csv", 2, "time", run_channels=["c", "a"], subset=True)
    np.testing.assert_array_equal(s.series[0], [[3, 1], [6, 4]])
    assert s.channels == ["c", "a"]
    with pytest.raises(DataError, match=r"not in the run: \['b'\]"):
        read_input(tmp_path / "s.csv", 2, "time", run_channels=["c", "a"], subset=False)
    with pytest.raises(DataError, match="header=false is for CSV files"):
        pd.DataFrame({"a": [1.0]}).to_parquet(tmp_path / "p.parquet")
        read_input(tmp_path / "p.parquet", 1, header=False)


def test_a_run_without_recorded_names_takes_them_from_its_training_folder(tmp_path):
    """A dataset=folder run whose checkpoint has no names (it predates them) reads them from
    dataset.loader.columns, else the header of its first training file; when that folder is
    gone, columns are taken by position, with a warning."""
    import shutil

    from src.encode import run_channels
    from src.run.load import load_config

    root = tmp_path / "logs"
    for c in ("x", "y"):
        _csv_files(root / c, [np.zeros((5, 6))], SHUFFLED)
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / "checkpoints").mkdir()
    torch.save({"state_dict": {}, "SeriesDataModule": {"n_channels": 6}},
               run / "checkpoints" / "last.ckpt")
    (run / ".hydra" / "config.yaml").write_text(
        "dataset:\n  root: " + str(root) + "\n  loader:\n    _target_: "
        "src.data.series_files.load_folder\n    root: ${..root}\n    labels: folders\n"
        "    time_column: time\n    columns: null\n")
    assert run_channels(run, load_config(run), "last.ckpt") == SHUFFLED
    cfg = load_config(run)
    cfg.dataset.loader.columns = [" ch1", "ch0"]
    assert run_channels(run, cfg, "last.ckpt") == ["ch1", "ch0"]
    shutil.rmtree(root)
    assert run_channels(run, load_config(run), "last.ckpt") is None


def test_a_run_without_names_encodes_by_position_with_a_warning(trained_run, reference,
                                                                tmp_path):
    series = reference[0][:2]
    logs = _csv_files(tmp_path / "logs", series, CH)
    with pytest.warns(UserWarning, match="the run records no channel names"):
        main([f"run_dir={trained_run}", f"input={logs}", f"output={tmp_path}/z.npy",
              "progress=false"])
    np.testing.assert_allclose(np.load(tmp_path / "z.npy"), _expected(reference, series),
                               atol=1e-6)


def test_a_folder_run_records_its_channel_names_in_the_checkpoint(tmp_path):
    """Training on CSV files records their names (SeriesDataModule state): src.encode then
    selects by name with the training folder gone."""
    import shutil

    from src.train import run
    from tests.conftest import compose_cfg

    root = tmp_path / "logs"
    for k, c in enumerate(("x", "y")):
        for i in range(3):
            x = np.random.default_rng(10 * k + i).normal(size=(12, 3))
            (root / c).mkdir(parents=True, exist_ok=True)
            pd.DataFrame(x, columns=[" a", "b", "c"]).to_csv(root / c / f"s{i}.csv", index=False)
    run_dir = tmp_path / "run"
    run(compose_cfg(["paths.output_dir=unused", "dataset=folder", f"dataset.root={root}",
                     "trainer.max_steps=2", "model.encoder.channels=8", "model.encoder.depth=2",
                     "model.encoder.reduced_size=8", "model.encoder.out_dim=4",
                     "dataset.batch_size=4", "threads=1", "callbacks.clusterability=null",
                     "eval.after_train=false"]), run_dir)
    state = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)
    assert state["SeriesDataModule"]["channel_names"] == ["a", "b", "c"]
    shutil.rmtree(root)  # the names now come from the checkpoint alone
    (run_dir / ".hydra").mkdir()
    shutil.copy(run_dir / "run_config.yaml", run_dir / ".hydra" / "config.yaml")
    x = np.random.default_rng(5).normal(size=(9, 3))
    for name, cols in (("abc", ["a", "b", "c"]), ("cab", ["c", "a", "b"])):
        (tmp_path / name).mkdir()
        pd.DataFrame(x, columns=["a", "b", "c"])[cols].to_csv(tmp_path / name / "s.csv",
                                                             index=False)
        main([f"run_dir={run_dir}", f"input={tmp_path / name}", f"output={tmp_path / name}.npy",
              "progress=false"])
    np.testing.assert_array_equal(np.load(tmp_path / "cab.npy"), np.load(tmp_path / "abc.npy"))
