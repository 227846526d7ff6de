"""TS-Rep framework. `from src import TSRep` gives the scikit-learn API (src/api.py), imported
on first use so that `import src` stays cheap."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from src.api import TSRep

__all__ = ["TSRep"]


def __getattr__(name: str) -> Any:
    if name == "TSRep":
        from src.api import TSRep

        return TSRep
    raise AttributeError(f"module 'src' has no attribute {name!r}")
