"""Which pipeline outputs two `make repro` runs wrote byte-identically, which differ, and why.

    python tools/compare_outputs.py --before CLONE_A --after CLONE_B [--markdown FILE]

Compares dvc.lock and every file under the output folders (data/, metrics/, results/, reports/) of
two checkouts by content, leaving out the raw recordings' import (data/raw/: DVC's own copy of the
source, checked by its md5 in data/raw/stitch-by-stitch.dvc). Each file that differs is either one
of the declared variable files (`VARIABLE`, with the reason it varies: docs/reliability.md lists the
same) or a real difference: the same inputs should give the same bytes, so any of those is worth a
look. Also lists the files only one side has, and how many are identical.
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

TOPS = ("data", "metrics", "results", "reports")
FILES = ("dvc.lock",)
LEFT_OUT = ("data/raw/",)
# The outputs that may differ between two runs of the same inputs, and why; none is a DVC output
# (dvc.lock holds no md5 of them) and none is in git.
VARIABLE = {
    "data/sim/timings.json": "the simulator's wall time per textile and which textiles were reused: the clock",
}


def digests(root: Path) -> dict[str, str]:
    files = {name: hashlib.md5((root / name).read_bytes()).hexdigest() for name in FILES if (root / name).is_file()}
    for top in TOPS:
        for path in sorted((root / top).rglob("*")):
            relative = path.relative_to(root).as_posix()
            if path.is_file() and not relative.startswith(LEFT_OUT) and path.name != ".gitignore":
                files[relative] = hashlib.md5(path.read_bytes()).hexdigest()
    return files


def variable_in(root: Path) -> list[str]:
    """The declared variable files that `root` holds."""
    return sorted(name for name in VARIABLE if (root / name).is_file())


def compare(before: dict[str, str], after: dict[str, str]) -> dict[str, list[str]]:
    """identical; changed (differing files that should not differ); variable (declared variable files
    that differ); only_before; only_after (declared variable files aside)."""
    shared = sorted(set(before) & set(after))
    differ = [f for f in shared if before[f] != after[f]]
    return {"identical": [f for f in shared if before[f] == after[f]],
            "changed": [f for f in differ if f not in VARIABLE],
            "variable": [f for f in differ if f in VARIABLE],
            "only_before": sorted(set(before) - set(after) - set(VARIABLE)),
            "only_after": sorted(set(after) - set(before) - set(VARIABLE))}


def report(result: dict[str, list[str]]) -> str:
    lines = [f"{len(result['identical'])} files byte-identical."]
    lines.append(f"\n{len(result['variable'])} differ, declared variable:"
                 + "".join(f"\n- `{f}`: {VARIABLE[f]}" for f in result["variable"]))
    for name, label in (("changed", "differ and should not (the same inputs give the same bytes)"),
                        ("only_before", "only before"), ("only_after", "only after")):
        lines.append(f"\n{len(result[name])} {label}:" + "".join(f"\n- `{f}`" for f in result[name]))
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True)
    parser.add_argument("--after", type=Path, required=True)
    parser.add_argument("--markdown", type=Path, default=None)
    args = parser.parse_args()
    result = compare(digests(args.before), digests(args.after))
    text = report(result)
    print(text)
    if args.markdown is not None:
        args.markdown.write_text(text)
    return 1 if result["changed"] or result["only_before"] or result["only_after"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
