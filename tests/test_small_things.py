"""Small things a newcomer trips over (issue 32): the mode of atomically written outputs,
where BorealTC's "skipping run" warnings point, and where the tests find the real data."""

from __future__ import annotations

import os
import stat
import warnings
from pathlib import Path

import numpy as np
import pytest

from src.io.files import merge_json_atomic, write_json_atomic

REPO = Path(__file__).resolve().parents[1]


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture
def umask():
    """Set the process umask for a test; the old one is restored afterwards."""
    old = os.umask(0o022)
    os.umask(old)
    yield lambda mask: os.umask(mask)
    os.umask(old)


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_atomic_json_gets_the_mode_of_a_plain_open(tmp_path, umask, mask, expected):
    umask(mask)
    atomic, plain = tmp_path / "metrics.json", tmp_path / "plain.txt"
    write_json_atomic(atomic, {"a": 1.0})
    plain.write_text("x")
    assert _mode(atomic) == _mode(plain) == expected
    assert not list(tmp_path.glob(".metrics.json.*"))  # no temporary file left


def test_rewriting_keeps_the_files_own_mode(tmp_path, umask):
    """As open(path, "w") does: a file someone made group-writable stays so."""
    umask(0o022)
    path = tmp_path / "environment.json"
    write_json_atomic(path, {"a": 1})
    path.chmod(0o660)
    assert merge_json_atomic(path, {"b": 2}) == {"a": 1, "b": 2}
    assert _mode(path) == 0o660


def test_a_training_runs_json_files_are_readable_like_its_other_outputs(trained_run):
    """The run made by conftest's real CLI: metrics.json and environment.json have the mode of
    every other file the run wrote (0644 under umask 022; the same whatever the umask)."""
    modes = {p.name: _mode(p) for p in trained_run.rglob("*") if p.is_file()}
    assert {"metrics.json", "environment.json"} <= modes.keys()
    plain = {m for name, m in modes.items() if not name.endswith(".json")}
    assert len(plain) == 1, modes
    assert modes["metrics.json"] == modes["environment.json"] == plain.pop()


def _boreal_run(folder: Path, run: str, seconds: float, imu: bool = True) -> None:
    """One BorealTC run: IMU at 100 Hz, wheels at 6.5 Hz, over `seconds`."""
    folder.mkdir(parents=True, exist_ok=True)
    if imu:
        t = np.arange(0, seconds, 0.01)
        (folder / f"imu_{run}.csv").write_text(
            "time,wx,wy,wz,ax,ay,az\n" + "".join(f"{x:.2f},{x},1,2,3,4,5\n" for x in t))
    t = np.arange(0, seconds, 1 / 6.5)
    (folder / f"pro_{run}.csv").write_text(
        "time,curL,curR,velL,velR\n" + "".join(f"{x},{2 * x},0,1,1\n" for x in t))


def test_borealtc_skip_warnings_name_the_projects_loader(tmp_path):
    """Called through Hydra's instantiate (as the dataset config does), the warnings point at
    src/data/borealtc.py, not at Hydra's internals, with a category of their own."""
    from hydra.utils import instantiate

    from src.data.borealtc import SkippedRunWarning

    for k in range(3):
        _boreal_run(tmp_path / "ASPHALT", f"{k:02d}", 4.0)
        _boreal_run(tmp_path / "ICE", f"{k:02d}", 4.0, imu=k != 1)  # ICE/01: no IMU file
    _boreal_run(tmp_path / "ICE", "03", 0.5)  # shorter than one window
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        splits = instantiate({"_target_": "src.data.borealtc.load_borealtc", "root": str(tmp_path),
                              "classes": ["ASPHALT", "ICE"], "windows": 1.0,
                              "test_fraction": 0.34})
    skips = [w for w in caught if "skipping run" in str(w.message)]
    assert splits.skipped == ["ICE/01", "ICE/03"]
    assert [str(w.message).split(":")[1].strip() for w in skips] == ["skipping run ICE/01",
                                                                    "skipping run ICE/03"]
    assert "imu_01.csv is missing" in str(skips[0].message)
    assert "shorter than one window of 50" in str(skips[1].message)
    loader = str(REPO / "src" / "data" / "borealtc.py")
    assert [w.filename for w in skips] == [loader, loader]
    assert all(issubclass(w.category, SkippedRunWarning) and issubclass(w.category, UserWarning)
               for w in skips)


def test_shared_data_folder_from_the_environment(monkeypatch, tmp_path):
    from tests.conftest import shared_data_dir

    monkeypatch.setenv("TSREP_SHARED_DATA", str(tmp_path))
    assert shared_data_dir() == tmp_path
    monkeypatch.setenv("TSREP_SHARED_DATA", "~/somewhere")
    assert shared_data_dir() == Path.home() / "somewhere"
    for unset in ("", "  "):
        monkeypatch.setenv("TSREP_SHARED_DATA", unset)
        assert shared_data_dir() == REPO.parent / "shared" / "data"
    monkeypatch.delenv("TSREP_SHARED_DATA")
    assert shared_data_dir() == REPO.parent / "shared" / "data"
