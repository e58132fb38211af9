"""Reading the per-run metrics the training stages write (metrics/<stage>/<variant>/<seed>.json)."""

from __future__ import annotations

import json
from pathlib import Path

from elastic_context.errors import DataError


def read_run_metrics(path: Path) -> dict:
    if not path.is_file():
        raise DataError(f"{path}: missing (run its train stage: dvc repro)")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DataError(f"{path}: not valid JSON ({error})") from None
