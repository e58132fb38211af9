"""Compare the test suite of two commits: the test ids each collects and each test file's count of
`assert` statements. A maintainer's script for a change that should keep every assertion (a faster
suite, moved modules): `python tools/compare_tests.py BEFORE [AFTER]` (AFTER: the working tree). It lists the ids gone and
new (a moved module's parametrised ids are both) and the count of asserts per file.

It collects each commit from a `git archive` of it, with that tree's src/ first on the path, so the
package imported is the commit's own. Exit 1 when AFTER collects fewer tests or a file holds fewer
asserts."""

from __future__ import annotations

import argparse
import ast
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def tree_of(revision: str | None, scratch: Path) -> Path:
    """The repository at `revision` (None: the working tree itself)."""
    if revision is None:
        return ROOT
    target = scratch / revision
    archive = subprocess.run(["git", "archive", revision], cwd=ROOT, capture_output=True, check=True).stdout
    target.mkdir(parents=True)
    archive_path = scratch / f"{revision}.tar"
    archive_path.write_bytes(archive)
    with tarfile.open(archive_path) as tar:
        tar.extractall(target, filter="data")
    return target


def collected_ids(tree: Path) -> set[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree / "src"), str(tree), str(tree / "tests")])}
    done = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider"], cwd=tree,
                          env=env, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"compare_tests: {tree}: collection failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return {line for line in done.stdout.splitlines() if "::" in line}


def assert_counts(tree: Path) -> dict[str, int]:
    return {path.name: sum(isinstance(node, ast.Assert) for node in ast.walk(ast.parse(path.read_text())))
            for path in sorted((tree / "tests").glob("*.py"))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before")
    parser.add_argument("after", nargs="?", default=None, help="a commit (default: the working tree)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        trees = [tree_of(revision, Path(scratch)) for revision in (args.before, args.after)]
        ids = [collected_ids(tree) for tree in trees]
        counts = [assert_counts(tree) for tree in trees]
    names = (args.before, args.after or "the working tree")
    dropped, added = sorted(ids[0] - ids[1]), sorted(ids[1] - ids[0])
    print(f"test ids: {len(ids[0])} at {names[0]}, {len(ids[1])} at {names[1]}; "
          f"{len(dropped)} gone, {len(added)} new")
    for test_id in dropped:
        print(f"  gone: {test_id}")
    for test_id in added:
        print(f"  new: {test_id}")
    fewer = []
    print(f"| file | asserts at {names[0]} | at {names[1]} |\n|---|---|---|")
    for name in sorted(set(counts[0]) | set(counts[1])):
        before, after = counts[0].get(name, 0), counts[1].get(name, 0)
        if before or after:
            print(f"| {name} | {before} | {after} |")
        if after < before:
            fewer.append(name)
    print(f"asserts: {sum(counts[0].values())} at {names[0]}, {sum(counts[1].values())} at {names[1]}; "
          f"files with fewer: {', '.join(fewer) or 'none'}")
    return 1 if len(ids[1]) < len(ids[0]) or fewer else 0


if __name__ == "__main__":
    sys.exit(main())
