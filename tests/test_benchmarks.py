"""The benchmarks behind `python -m src.bench` (src/benchmarks/): what they time and that
the options they compare change no loss."""

from __future__ import annotations

import pytest
import torch


def test_the_ab_benchmark_times_both_variants_and_dropping_dead_taps_changes_no_loss(
        monkeypatch):
    """python -m src.bench --ab dead_taps=drop,keep: 5 steps of the real BasicMotions views,
    bit-identical losses (dropping a tap that reads only padding is exact), both timed, and
    the switch restored to the first variant."""
    import src.models.encoder as E
    from src.benchmarks.ab import ab

    monkeypatch.setattr(E, "live_taps", E.live_taps)  # restored after the test
    out = ab("basicmotions", "dead_taps", ["keep", "drop"], steps=5, wall=False)
    assert out["max_rel_loss_diff"] == 0.0
    assert out["keep_ms"] > 0 and out["drop_ms"] > 0
    assert E.live_taps(3, 64, 100) == 3  # "keep" is restored at the end: the first variant
    with pytest.raises(SystemExit, match="unknown setting 'nope'"):
        ab("basicmotions", "nope", ["a", "b"], steps=4, wall=False)


def test_the_ab_benchmark_gives_each_inexact_option_its_own_optimiser_and_step(monkeypatch):
    """python -m src.bench --ab adam=foreach,fused / wnorm_cache=off,on (docs/performance.md):
    the second variant really trains with torch's fused Adam / under parametrize.cached()
    (recorded by spies), the losses stay within float rounding (neither is bit-exact, which
    is why neither is the default), and a wrong value is one line."""
    import contextlib

    import src.benchmarks.ab as B

    made, cached = [], []
    real_adam, real_cached = torch.optim.Adam, B.parametrize.cached

    def adam(params, **kw):
        made.append(kw)
        return real_adam(params, **kw)

    @contextlib.contextmanager
    def counting_cached():
        cached.append(1)
        with real_cached():
            yield

    monkeypatch.setattr(B.torch.optim, "Adam", adam)
    monkeypatch.setattr(B.parametrize, "cached", counting_cached)
    out = B.ab("japanesevowels", "adam", ["foreach", "fused"], steps=5, wall=False)
    assert [kw.get("fused", False) for kw in made] == [False, True]
    assert out["max_rel_loss_diff"] < 1e-5 and out["foreach_ms"] > 0 and out["fused_ms"] > 0
    assert cached == []
    out = B.ab("japanesevowels", "wnorm_cache", ["off", "on"], steps=5, wall=False)
    assert len(cached) == 5  # one cached() per step of the "on" variant only
    assert out["max_rel_loss_diff"] < 1e-5
    for setting in ("adam", "wnorm_cache"):
        with pytest.raises(SystemExit, match=f"{setting} takes"):
            B.ab("japanesevowels", setting, ["nope", "other"], steps=4, wall=False)
