"""TS-Rep framework. `from src import TSRep` gives the scikit-learn API (src/api.py), imported
on first use so that `import src` stays cheap (it imports no torch: the OpenMP wait policy
below must be set first)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from src.machine.threads import set_wait_policy

# OpenMP workers that sleep between parallel regions, not spin (read when torch loads
# libgomp, so before any torch import; a user's OMP_WAIT_POLICY / GOMP_SPINCOUNT is kept):
# with another process on a core, spinning workers made 2-thread training 70x slower
# (src/machine/threads.py, docs/performance.md "Threads on a busy machine").
set_wait_policy()


def _store_setting(path: str, key: str, default: Any) -> Any:
    """The `store` resolver of conf/dataset/packed.yaml: a packed store's source setting."""
    from src.data.packed import source_setting

    return source_setting(path, key, default)


def _register_resolvers() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("store"):
        OmegaConf.register_new_resolver("store", _store_setting)


_register_resolvers()

if TYPE_CHECKING:
    from src.api import TSRep

__all__ = ["TSRep"]


def __getattr__(name: str) -> Any:
    if name == "TSRep":
        from src.api import TSRep

        return TSRep
    raise AttributeError(f"module 'src' has no attribute {name!r}")
