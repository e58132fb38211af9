"""Which pipeline outputs two `make repro` runs wrote byte-identically, and which differ.

    python tools/compare_outputs.py --before CLONE_A --after CLONE_B [--markdown FILE]

Compares every file under the output folders (data/, metrics/, results/, reports/) of two
checkouts by content, leaving out the raw recordings' import (data/raw/), the episode files
(data/sim/episodes/: each records the wall time its simulation took; tests/test_pipeline.py
compares their data) and the MLflow run records (results/mlflow_runs/: a run id is new with every
training). Lists the files that differ, those
only one side has, and how many are identical.
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

TOPS = ("data", "metrics", "results", "reports")
LEFT_OUT = ("data/raw/", "data/sim/episodes/", "results/mlflow_runs/")


def digests(root: Path) -> dict[str, str]:
    files = {}
    for top in TOPS:
        for path in sorted((root / top).rglob("*")):
            relative = path.relative_to(root).as_posix()
            if path.is_file() and not relative.startswith(LEFT_OUT) and path.name != ".gitignore":
                files[relative] = hashlib.md5(path.read_bytes()).hexdigest()
    return files


def compare(before: dict[str, str], after: dict[str, str]) -> dict[str, list[str]]:
    shared = sorted(set(before) & set(after))
    return {"identical": [f for f in shared if before[f] == after[f]],
            "changed": [f for f in shared if before[f] != after[f]],
            "only_before": sorted(set(before) - set(after)), "only_after": sorted(set(after) - set(before))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True)
    parser.add_argument("--after", type=Path, required=True)
    parser.add_argument("--markdown", type=Path, default=None)
    args = parser.parse_args()
    result = compare(digests(args.before), digests(args.after))
    lines = [f"{len(result['identical'])} files byte-identical."]
    for name, label in (("changed", "differ"), ("only_before", "only before"), ("only_after", "only after")):
        lines.append(f"\n{len(result[name])} {label}:" + "".join(f"\n- `{f}`" for f in result[name]))
    text = "\n".join(lines) + "\n"
    print(text)
    if args.markdown is not None:
        args.markdown.write_text(text)


if __name__ == "__main__":
    main()
