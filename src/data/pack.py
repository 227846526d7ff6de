"""Pack any dataset into a memory-mapped ragged store (src.data.packed) for out-of-core
training: `python -m src.data.pack <dataset overrides> output=<dir>`, e.g.

    python -m src.data.pack dataset=basicmotions output=/data/bm_packed
    python -m src.data.pack dataset=folder dataset.root=/logs output=/data/logs_packed
    python -m src.train dataset=packed dataset.path=/data/logs_packed

The dataset overrides compose conf/config.yaml's dataset group as src.train does (any
loader: npz, folder, published, uci_robot, borealtc; `dataset.length` too). Other keys:
output (required), overwrite=false (replace an existing store), dtype=float32|float64 (of
the stored values; float32 rounds float64 input, with a warning saying by how much),
progress=true. The manifest records the source dataset config: `dataset=packed` takes its
batch sizes, standardisation rules and evaluation options from there (src.data.packed,
STORE_SETTINGS), unless the train command overrides them. The writing itself, atomic and
checksummed, is src.data.store_writer.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from src.data.packed import MANIFEST
from src.data.series import DataError
from src.data.store_writer import DTYPES, check_output, pack_splits, train_command
from src.io.commands import exit_on_help, python

ARGS: dict[str, Any] = {"output": None, "overwrite": False, "dtype": "float32",
                        "progress": True}


def parse_args(argv: list[str]) -> tuple[dict[str, Any], list[str]]:
    """(the pack keys over ARGS, the Hydra overrides of the dataset config)."""
    from omegaconf import OmegaConf

    bad = [a for a in argv if "=" not in a]
    if bad:
        raise DataError(f"arguments must be key=value (or Hydra overrides); got {bad}")
    mine = [a for a in argv if a.split("=", 1)[0] in ARGS]
    given = OmegaConf.to_container(OmegaConf.from_dotlist(mine))
    args = {**ARGS, **given}
    if args["output"] is None:
        raise DataError(f"missing output=<folder>\nusage: {python()} -m src.data.pack "
                        "<dataset overrides, e.g. dataset=npz dataset.path=x.npz> output=<dir>")
    for key in ("overwrite", "progress"):
        if not isinstance(args[key], bool):
            raise DataError(f"{key}={args[key]!r}: must be true or false")
    if args["dtype"] not in DTYPES:
        raise DataError(f"dtype={args['dtype']!r}: choose {' or '.join(DTYPES)}")
    return args, [a for a in argv if a not in mine]


def pack(argv: list[str]) -> tuple[Path, str]:
    """Run the command: compose the dataset config, load it, write the store. Returns the
    store path and the train command for it."""
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from src.data.transforms import with_length
    from src.io.paths import CONF

    args, overrides = parse_args(argv)
    output = Path(str(args["output"])).expanduser().absolute()
    check_output(output, bool(args["overwrite"]))
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    loader = with_length(instantiate(cfg.dataset.loader), cfg.dataset.get("length"))
    splits = loader()
    out = pack_splits(splits, output, dataset=OmegaConf.to_container(cfg.dataset, resolve=True),
                      zero_padding=bool(cfg.dataset.get("zero_padding", False)),
                      dtype=args["dtype"], overwrite=bool(args["overwrite"]),
                      progress=bool(args["progress"]))
    return out, train_command(out)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    exit_on_help(argv, __doc__)
    try:
        out, command = pack(argv)
    except DataError as e:
        raise SystemExit(f"error: {e}") from None
    manifest = json.loads((out / MANIFEST).read_text())
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    counts = ", ".join(f"{s['n_series']} {name}" for name, s in manifest["splits"].items())
    print(f"packed {counts} series ({manifest['channels']} channels, {manifest['dtype']}, "
          f"{size / 2**20:.1f} MiB) -> {out}\ntrain on it: {command}")


if __name__ == "__main__":
    main()
