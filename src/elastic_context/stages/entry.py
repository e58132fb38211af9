"""What every stage's `main()` does around its work: parse the arguments, run, report one line.

An `ElasticContextError` (bad params, unusable data, an unreachable store) is one line on stderr,
`<stage>: error: <message>`, and exit code 1 (errors.py); success prints the stage's summary line.

A stage run as its own process (`python -m elastic_context.stages.<name>`, as dvc.yaml runs it)
keeps the cyclic collector waiting while it imports, then freezes what its imports made before its
work and everything once its work is done (`gc.freeze`): torch, Lightning, PyG and MLflow leave half
a million objects that live as long as the process, and the collector would otherwise go over that
growing heap in several full passes while the stage imports, in more while it works and once more
as the process exits (benchmarks/stage_gc.py). What the work makes is collected as always while it
works. So that the collector waits from the start, every stage module imports this one before any
other but the standard library's (tests/test_stage_entry.py). Anywhere else, importing this module or
calling `stage_main` with `argv` leaves the process's collector as it is.
"""

from __future__ import annotations

import argparse
import gc
import sys
from pathlib import Path
from typing import Callable

from elastic_context.errors import ElasticContextError

EXIT_STAGE_ERROR = 1


def started_as_a_stage(command_line: list[str]) -> bool:
    """Whether an interpreter started with `command_line` (`sys.orig_argv`) runs a stage module with `-m`."""
    return "-m" in command_line[:-1] and command_line[command_line.index("-m") + 1].startswith(f"{__package__}.")


_collector_held = started_as_a_stage(sys.orig_argv)
if _collector_held:
    gc.disable()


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
    if _collector_held:
        gc.enable()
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
