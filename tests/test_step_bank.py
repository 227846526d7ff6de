"""Issue 18: the NN bank counted in steps, for data too large for the epoch-based rules."""

from __future__ import annotations

import logging

import pytest

import src.callbacks.bank as bank_mod
from tests.conftest import compose_cfg
from tests.test_train import _fit as _fit_full

SMALL = ["model.encoder.depth=2", "model.encoder.channels=8", "model.encoder.reduced_size=8",
         "callbacks.clusterability.every_n_epochs=0"]  # the rules, not the encoder, are tested


def _fit(overrides: list[str], steps: int):
    return _fit_full([*SMALL, *overrides], steps)


def test_warmup_steps_start_the_nn_positive_at_that_step():
    # BasicMotions, batch 8: 5 steps per epoch; warm-up 7 steps (epoch 1, its third step).
    _, _, rows = _fit(["model.bank.warmup_steps=7", "model.bank.p=1.0"], steps=12)
    assert [f for _, f in rows] == [0.0] * 7 + [1.0] * 5


def test_a_line_says_when_the_nn_positive_starts(caplog):
    with caplog.at_level(logging.INFO, logger="src.systems.triplet"):
        _fit(["model.bank.warmup_steps=3", "model.bank.p=1.0"], steps=5)
    assert [r.getMessage() for r in caplog.records if "nearest-neighbour" in r.getMessage()] \
        == ["nearest-neighbour positive from step 4 (epoch 0) on"]


def test_a_warm_up_longer_than_the_run_is_warned_about():
    # 30 epochs x 5 steps = step 150 > max_steps 6: the NN positive would never be used.
    with pytest.warns(UserWarning, match=r"starts at step 150 .*never be used"):
        _fit([], steps=6)
    with pytest.warns(UserWarning, match=r"starts at step 9 \(model.bank.warmup_steps=9\)"):
        _fit(["model.bank.warmup_steps=9"], steps=6)


def _refresh_steps(monkeypatch, overrides: list[str], steps: int) -> list[int]:
    seen: list[int] = []
    original = bank_mod.train_representations

    def counted(trainer, pl_module):
        seen.append(trainer.global_step)
        return original(trainer, pl_module)

    monkeypatch.setattr(bank_mod, "train_representations", counted)
    _fit(["model.bank.mode=epoch", *overrides], steps=steps)
    return seen


def test_epoch_bank_refreshes_every_n_steps_once_it_can_be_read(monkeypatch):
    # Refresh after steps 2, 4, 6, 8, 10 (global_step = steps done); warm-up 6 steps: the
    # bank made at 2 serves steps 2-3 and the one at 4 steps 4-5, before any NN positive:
    # skipped. The bank made at 6 is the first one read.
    assert _refresh_steps(monkeypatch, ["model.bank.warmup_steps=6",
                                        "model.bank.refresh_every_n_steps=2"], 11) == [6, 8, 10]
    # No warm-up: every refresh is read.
    assert _refresh_steps(monkeypatch, ["model.bank.warmup_steps=0",
                                        "model.bank.refresh_every_n_steps=3"], 10) == [3, 6, 9]


def test_epoch_bank_with_step_warmup_refreshes_at_epoch_ends_once_needed(monkeypatch):
    # 5 steps per epoch; warm-up 12 steps: the epoch ends at steps 5, 10, 15 (global_step);
    # the one at 5 serves steps 5-9 (< 12): skipped; the one at 10 serves 10-14: made.
    assert _refresh_steps(monkeypatch, ["model.bank.warmup_steps=12"], 15) == [10, 15]


def test_previous_epoch_bank_takes_the_crops_every_n_steps():
    # 40 series, batch 8: after 5 steps every series wrote its positive crop to the staging
    # table; with a refresh every 5 steps and p = 1 every positive from step 5 on is replaced.
    system, _, rows = _fit(["model.bank.mode=previous_epoch", "model.bank.warmup_steps=5",
                            "model.bank.refresh_every_n_steps=5", "model.bank.p=1.0"], steps=8)
    assert [f for _, f in rows] == [0.0] * 5 + [1.0] * 3
    assert bool(system.bank.filled.all())


@pytest.mark.parametrize("key,value", [("model.bank.warmup_steps", -1),
                                       ("model.bank.refresh_every_n_steps", 0)])
def test_step_settings_out_of_range_are_refused(key, value):
    from src.run.config_checks import ConfigError, check_config

    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        check_config(compose_cfg([f"{key}={value}"]))
