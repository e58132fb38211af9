"""What every stage's `main()` does around its work: parse the arguments, run, report one line.

An `ElasticContextError` (bad params, unusable data, an unreachable store) is one line on stderr,
`<stage>: error: <message>`, and exit code 1 (errors.py); success prints the stage's summary line.

A stage run as its own process (its arguments from the command line) freezes what its imports made
before its work, and everything once its work is done (`gc.freeze`): torch, Lightning, PyG and
MLflow leave half a million objects that live as long as the process, and the cyclic collector
would otherwise go over all of them in every full pass while the stage works and once more as the
process exits (benchmarks/stage_gc.py). What the work makes is collected as always while it works.
Called in-process with `argv`, it leaves the caller's collector as it is.
"""

from __future__ import annotations

import argparse
import gc
import sys
from pathlib import Path
from typing import Callable

from elastic_context.errors import ElasticContextError

EXIT_STAGE_ERROR = 1


def add_path_options(parser: argparse.ArgumentParser, **defaults: str) -> None:
    """One `--<name>` path option per keyword (`metrics_dir` → `--metrics-dir`), with its default."""
    for name, default in defaults.items():
        parser.add_argument("--" + name.replace("_", "-"), type=Path, default=Path(default))


def stage_main(stage: str, parser: argparse.ArgumentParser, argv: list[str] | None,
               work: Callable[[argparse.Namespace], str]) -> int:
    """Run `work(args)`, which returns the summary line to print, as the stage `stage`."""
    args = parser.parse_args(argv)
    own_process = argv is None
    if own_process:
        gc.freeze()
    try:
        summary = work(args)
    except ElasticContextError as error:
        print(f"{stage}: error: {error}", file=sys.stderr)
        return EXIT_STAGE_ERROR
    finally:
        if own_process:
            gc.freeze()
    print(summary)
    return 0
