"""Atomic file output: a reader (or a rerun) never sees a half-written file.

Every writer goes to a temporary file in the destination's directory, flushes it to disk, then
renames it over the destination (rename is atomic on POSIX within a filesystem). On any error
the temporary file is removed and the destination is left as it was.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

from elastic_context.errors import DataError


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(destination: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to `destination`; rename it there when the block succeeds.

    The temporary name keeps the destination's suffix (or `suffix`), so libraries that pick a
    format from the extension (matplotlib, h5py) behave as for the real file.
    """
    destination = Path(destination)
    destination.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{destination.name}.", suffix=(suffix if suffix is not None else destination.suffix) + ".tmp",
        dir=destination.parent,
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o666 & ~_current_umask())  # mkstemp creates 0600; give the usual mode
        os.replace(tmp, destination)
    finally:
        tmp.unlink(missing_ok=True)


def csv_text(header: list[str], rows) -> str:
    """A CSV table as text (newline line ends), e.g. for an MLflow artifact."""
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return table.getvalue()


def write_text_atomic(destination: str | os.PathLike, text: str) -> None:
    with atomic_path(destination) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(destination: str | os.PathLike, payload: Any) -> None:
    write_text_atomic(destination, json.dumps(payload, indent=2, sort_keys=False, allow_nan=False) + "\n")


def remove_stale_temporaries(*directories: str | os.PathLike) -> list[Path]:
    """Delete the temporaries an interrupted writer (kill -9, power loss) left in `directories`.

    A stage calls this for its own output directories before writing: one stage runs at a time in
    a workspace, so any temporary there is stale, and inside a DVC-tracked directory it would
    otherwise be hashed, cached and pushed along with the real outputs."""
    removed = []
    for directory in map(Path, directories):
        for stale in directory.glob(".*.tmp") if directory.is_dir() else ():
            stale.unlink(missing_ok=True)
            removed.append(stale)
    return removed


def save_torch_atomic(destination: str | os.PathLike, payload: Any) -> None:
    """torch.save, atomically and byte-for-byte reproducible: saving to a path names the archive's
    inner folder after the (random) temporary file, so the bytes are produced in memory first."""
    import io

    import torch

    buffer = io.BytesIO()
    torch.save(payload, buffer)
    with atomic_path(destination) as tmp:
        tmp.write_bytes(buffer.getvalue())


def load_torch_payload(path: str | os.PathLike, required: tuple[str, ...], rerun: str) -> dict:
    """A checkpoint saved by `save_torch_atomic`, tensors only (weights_only): a DataError naming the
    file when it is not a torch archive or lacks a key this version needs (`rerun`: what rebuilds it)."""
    import pickle
    import zipfile

    import torch

    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, zipfile.BadZipFile, EOFError, RuntimeError) as error:
        # RuntimeError: torch's own "PytorchStreamReader failed reading zip archive" for a damaged file
        raise DataError(f"{path}: not a readable model file ({type(error).__name__}: {str(error)[:120]}); {rerun}") from None
    missing = [key for key in required if not isinstance(payload, dict) or key not in payload]
    if missing:
        raise DataError(f"{path}: not a model of this version (no {', '.join(missing)}); {rerun}")
    return payload


def load_state_dict_or_fail(module, state: dict, path: str | os.PathLike, rerun: str) -> None:
    """module.load_state_dict(state), with a mismatch (other widths, missing tensors) a DataError naming the file."""
    try:
        module.load_state_dict(state)
    except RuntimeError as error:  # what load_state_dict raises for missing, unexpected or misshapen tensors
        first = str(error).splitlines()[1:2] or [str(error)]
        raise DataError(f"{path}: its weights do not fit this version's network ({first[0].strip()[:160]}); {rerun}") from None
