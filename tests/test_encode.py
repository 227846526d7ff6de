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
from src.represent import encode_series, encode_set

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def reference(trained_run):
    """(raw BasicMotions test series, training-pipeline encoder, train mean, train std)."""
    from src.runs import load_run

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
