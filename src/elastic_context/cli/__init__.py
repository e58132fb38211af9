"""The `elastic-context` command line: one entry point, one subcommand per user task, one module per
audience (science on recordings and episodes: `real`, `sim`; the params: `params`; running the
project as a team: `operations`). A command parses, calls a library function and prints.

Errors a user can fix (bad file, bad value: an `ElasticContextError`) end with one line on stderr
and exit code 2; nothing is printed on stdout then.
"""

from __future__ import annotations

import argparse
import sys

from elastic_context.cli import operations, params, real, registry, sim
from elastic_context.errors import ElasticContextError

EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="elastic-context", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    sim.add_ec_command(commands)
    for audience in (real, sim, params, operations, registry):
        audience.add_commands(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except ElasticContextError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
