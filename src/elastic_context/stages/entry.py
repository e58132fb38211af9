"""What every stage's `main()` does around its work: parse the arguments, run, report one line.

An `ElasticContextError` (bad params, unusable data, an unreachable store) is one line on stderr,
`<stage>: error: <message>`, and exit code 1 (errors.py); success prints the stage's summary line.
"""

from __future__ import annotations

import argparse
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
    try:
        summary = work(args)
    except ElasticContextError as error:
        print(f"{stage}: error: {error}", file=sys.stderr)
        return EXIT_STAGE_ERROR
    print(summary)
    return 0
