"""Put the report stage's results at a glance (reports/glance.md) into README.md, under its two commands.

    python tools/readme_glance.py           # rewrite README.md's block from reports/glance.md
    python tools/readme_glance.py --check   # exit 1, naming the file, when README.md's block is not the report's

The block lies between glance.BEGIN and glance.END (written right after README.md's first code block
when it is missing); its links are made relative to the repository root. README.md is written atomically.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from elastic_context.io import write_text_atomic  # noqa: E402
from elastic_context.reports import glance  # noqa: E402


def with_block(readme: str, block: str) -> str:
    """`readme` with its glance block replaced by `block` (inserted after the first code block if absent)."""
    if glance.BEGIN in readme:
        start = readme.index(glance.BEGIN)
        end = readme.index(glance.END, start) + len(glance.END)
        return readme[:start] + block + readme[end:]
    fence = readme.index("```", readme.index("```") + 3) + 3
    return readme[:fence] + "\n\n" + block + readme[fence:]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    parser.add_argument("--glance", type=Path, default=ROOT / "reports" / "glance.md")
    parser.add_argument("--check", action="store_true", help="only check that README.md carries the report's block")
    args = parser.parse_args(argv)
    try:
        block = glance.readme_block(args.glance.read_text(encoding="utf-8"))
        readme = args.readme.read_text(encoding="utf-8")
    except OSError as error:
        print(f"readme_glance: {error.filename}: {error.strerror}", file=sys.stderr)
        return 2
    updated = with_block(readme, block)
    if args.check:
        if updated != readme:
            print(f"readme_glance: {args.readme}: its results at a glance differ from {args.glance} "
                  "(run: python tools/readme_glance.py)", file=sys.stderr)
            return 1
        return 0
    if updated != readme:
        write_text_atomic(args.readme, updated)
    return 0


if __name__ == "__main__":
    sys.exit(main())
