"""`python -m src.data.download <name>`: fetch a dataset's public files into data/<name>/.

Downloads with pooch (a progress bar, RETRIES retries of a failed transfer). Checks: the byte
count against the server's Content-Length, the CRC of every zip member, the md5 of every file
whose md5 is known (UCI), and that every expected file is there after unpacking. Does nothing
for a dataset whose files are already present.
"""

from __future__ import annotations

import argparse
import http.client
import os
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import pooch

from src.data.borealtc import CLASSES as BOREAL_CLASSES
from src.data.published import HAS_VAL_TEST, REPO, STEMS
from src.data.uci_robot import PROBLEMS

FIGSHARE = "https://figshare.com/ndownloader/articles/{}?private_link={}"
UCI_FILE = "https://archive.ics.uci.edu/ml/machine-learning-databases/robotfailure-mld/{}"
UCI_ZIP = "https://archive.ics.uci.edu/static/public/138/robot+execution+failures.zip"
BOREAL_ZIP = "https://github.com/norlab-ulaval/BorealTC/archive/refs/heads/main.zip"
UCI_MD5 = {
    "lp1": "4ba60d58e515e959c5ea10d14e362ba8",
    "lp2": "086d55cf3eafd6b6c560ea6cf28e5e02",
    "lp3": "e1d6f897b7577478341e3ae24995f292",
    "lp4": "dc383837f860b2005477618d67ece1e6",
    "lp5": "0243757a505b6b3362269e68be3d833b",
}
# figshare article ids and private-link tokens (REFERENCE.md §5), per dataset and variant.
ARTICLES = {
    ("manipulation", "fixed"): (21277911, "c160601888f51f005344"),
    ("manipulation", "varying"): (21277914, "f24a7268d63765299b0c"),
    ("wmr", "fixed"): (21280527, "367dabc7b8aec49a4d5a"),
    ("wmr", "varying"): (21280530, "5db078c218152f1a7d94"),
    ("qcat6", "fixed"): (21280533, "3e337bf73212a776b688"),
    ("qcat", "fixed"): (21280548, "26db47f3627a37ab1eab"),
    ("putany", "fixed"): (21280554, "6ca2330ecfa5e447c5d3"),
}


RETRIES = 2  # further tries of a transfer that failed (pooch waits 1 s, then 2 s)


class DownloadError(RuntimeError):
    """A download failed or did not pass its checks; the message says which file and why."""


@dataclass(frozen=True)
class Source:
    """Files of a dataset that come from one place.

    files:  path relative to the dataset root -> md5 (None when unknown). Present = all exist.
    urls:   (url, is_zip) alternatives, tried in order. A zip gives the files by base name,
            or, with `inside`, the members below that folder (path relative to it).
    """

    files: dict[str, str | None]
    urls: tuple[tuple[str, bool], ...]
    inside: str | None = None
    label: str = ""


def sources(name: str) -> list[Source]:
    """Where each file of dataset `name` comes from."""
    if name in STEMS:
        out = []
        for variant, stem in STEMS[name].items():
            parts = ["training", "val", "test"] + (["val_test"] if name in HAS_VAL_TEST else [])
            article = FIGSHARE.format(*ARTICLES[(name, variant)])
            out.append(Source({f"{stem}_{p}_set.npz": None for p in parts}, ((article, True),),
                              label=f"{name} ({variant})"))
        return out
    if name == "uci_robot":
        return [Source({f"{p}.data": UCI_MD5[p]},
                       ((UCI_FILE.format(f"{p}.data"), False), (UCI_ZIP, True)), label=p)
                for p in PROBLEMS]
    if name == "borealtc":
        return [Source({f"{c}/pro_00.csv": None for c in BOREAL_CLASSES}, ((BOREAL_ZIP, True),),
                       inside="data/borealtc", label="borealtc")]
    raise DownloadError(f"unknown dataset {name!r}; choose from {', '.join(DATASETS)}")


DATASETS = (*STEMS, "uci_robot", "borealtc")


def md5sum(path: Path) -> str:
    return pooch.file_hash(str(path), alg="md5")


def fetch(url: str, folder: Path, name: str, md5: str | None = None) -> Path:
    """Download `url` to folder/name with pooch (a progress bar, RETRIES retries), checking
    the byte count against Content-Length and the md5 if given."""
    pup = pooch.create(path=folder, base_url="", urls={name: url}, retry_if_failed=RETRIES,
                       registry={name: None if md5 is None else f"md5:{md5}"})
    downloader = pooch.HTTPDownloader(progressbar=True, chunk_size=1 << 16, timeout=60,
                                      headers={"User-Agent": "tsrep-framework"})
    try:
        return Path(pup.fetch(name, downloader=downloader))
    except ValueError as e:  # pooch: the hash does not match (the file is deleted)
        raise DownloadError(f"{url}: {e}") from None
    except OSError as e:  # requests' errors are OSErrors; a short body is one of them
        short = _incomplete(e)
        if short is None:
            raise
        raise DownloadError(f"{url}: received {short.partial} bytes, Content-Length is "
                            f"{short.partial + short.expected}") from None


def _incomplete(error: BaseException | None) -> http.client.IncompleteRead | None:
    """The IncompleteRead (bytes read, bytes missing) that urllib3 raised under requests'
    ConnectionError/ChunkedEncodingError, if that is why the download failed."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, http.client.IncompleteRead) and isinstance(error.partial, int):
            return error
        error = next((a for a in error.args if isinstance(a, BaseException)),
                     error.__cause__ or error.__context__)
    return None


def _member_target(member: str, inside: str | None, wanted: set[str]) -> str | None:
    """Path (relative to the root) that a zip member goes to, or None to leave it out."""
    path = PurePosixPath(member)
    if member.endswith("/") or ".." in path.parts or path.is_absolute():
        return None
    if inside is None:
        return path.name if path.name in wanted else None
    parts, sub = path.parts, PurePosixPath(inside).parts
    for i in range(len(parts) - len(sub)):
        if parts[i:i + len(sub)] == sub:
            return PurePosixPath(*parts[i + len(sub):]).as_posix()
    return None


def unpack(archive: Path, root: Path, source: Source) -> list[str]:
    """Extract the wanted members of a zip into root with pooch.Unzip (zipfile checks each
    member's CRC), by way of a folder beside the archive."""
    try:
        with zipfile.ZipFile(archive) as z:
            targets = {m: t for m in z.namelist()
                       if (t := _member_target(m, source.inside, set(source.files)))}
        if not targets:
            return []
        into = archive.with_name(archive.name + ".unzip")
        pooch.Unzip(members=list(targets), extract_dir=str(into))(str(archive), "download", None)
    except zipfile.BadZipFile as e:
        raise DownloadError(f"{archive.name}: corrupt zip archive ({e})") from None
    for member, target in targets.items():
        dest = root / target
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(into / member, dest)
    return list(targets.values())


def _check(root: Path, source: Source) -> None:
    """Every expected file present, with the expected md5 where known."""
    for rel, md5 in source.files.items():
        path = root / rel
        if not path.is_file():
            raise DownloadError(f"{path} is missing after the download of {source.label}")
        if md5 is not None and (got := md5sum(path)) != md5:
            path.unlink()
            raise DownloadError(f"{path}: md5 {got} does not match the expected {md5}; removed it")


def present(root: Path, source: Source) -> bool:
    """All files of a source exist. An existing file with a wrong known md5 is an error."""
    if not all((root / rel).is_file() for rel in source.files):
        return False
    for rel, md5 in source.files.items():
        if md5 is not None and (got := md5sum(root / rel)) != md5:
            raise DownloadError(f"{root / rel} exists but its md5 {got} is not the expected "
                                f"{md5}; delete it or run with --force")
    return True


def download(name: str, root: str | Path | None = None, force: bool = False) -> Path:
    """Fetch dataset `name` into root (default <repo>/data/<name>); no-op when present."""
    srcs = sources(name)
    root = Path(root) if root is not None else REPO / "data" / name
    created = not root.exists()
    logger = pooch.get_logger()
    level = logger.level
    logger.setLevel("WARNING")  # pooch's "Downloading ..." and hash lines: this module speaks
    try:
        _download(srcs, root, force)
    except DownloadError:
        if created and root.is_dir() and not any(root.iterdir()):
            root.rmdir()  # leave no empty folder behind
        raise
    finally:
        logger.setLevel(level)
    return root


def _download(srcs: list[Source], root: Path, force: bool) -> None:
    for source in srcs:
        if not force and present(root, source):
            print(f"{source.label}: already present in {root}")
            continue
        errors = []
        for url, is_zip in source.urls:
            try:
                with tempfile.TemporaryDirectory(dir=_mkdir(root)) as tmp:
                    if is_zip:
                        unpack(fetch(url, Path(tmp), "archive.zip"), root, source)
                    else:  # into tmp first: a failed --force download keeps the old file
                        ((rel, md5),) = source.files.items()
                        os.replace(fetch(url, Path(tmp), Path(rel).name, md5=md5), root / rel)
                _check(root, source)
                print(f"{source.label}: downloaded into {root}")
                break
            except (OSError, DownloadError) as e:  # URLError and HTTPError are OSErrors
                errors.append(f"{url}: {e}")
        else:
            raise DownloadError(f"{source.label}: every source failed: " + " | ".join(errors))


def _mkdir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m src.data.download", description=__doc__)
    parser.add_argument("name", choices=DATASETS, help="dataset to download")
    parser.add_argument("--root", help="target folder (default data/<name> in the repository)")
    parser.add_argument("--force", action="store_true", help="download even if present")
    args = parser.parse_args(argv)
    try:
        download(args.name, args.root, args.force)
    except DownloadError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
