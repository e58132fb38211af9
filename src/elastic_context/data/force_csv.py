"""A user's own force recording: CSV with header `extension_m,force_n` (SI units)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from elastic_context.errors import DataError


def read_force_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a recording with header `extension_m,force_n`; returns (extension [m], force [N])."""
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            header = [name.strip() for name in (reader.fieldnames or [])]
            missing = {"extension_m", "force_n"} - set(header)
            if missing:
                raise DataError(f"{path}: header must contain extension_m,force_n; missing {', '.join(sorted(missing))}")
            reader.fieldnames = header
            extension, force = [], []
            for line_number, row in enumerate(reader, start=2):
                try:
                    extension.append(float(row["extension_m"]))
                    force.append(float(row["force_n"]))
                except (TypeError, ValueError):
                    raise DataError(f"{path}:{line_number}: not a number in extension_m/force_n: {row}") from None
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a text CSV file") from None
    return np.asarray(extension), np.asarray(force)
