"""Table I on a second repetition of the default folds: keep another run's reports/table1.md here.

    cp -a . ../rep-sim && (cd ../rep-sim && make exp SET="train_sim.seeds=[5,6,7,8,9]")
    python -m studies.table1_repetition --reports ../rep-sim/reports

Copies that run's table1.md and its two figures beside this file (table1_seeds5-9*), and prints
the verdict lines of its "What the numbers say" section.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
FILES = {"table1.md": "table1_seeds5-9.md", "figures/sim_error_by_k.png": "table1_seeds5-9_error_by_k.png",
         "figures/sim_forecasts.png": "table1_seeds5-9_forecasts.png"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reports", type=Path, required=True, help="the reports/ of the run with train_sim seeds 5-9")
    parser.add_argument("--into", type=Path, default=HERE, help="where the copies go (default: this folder)")
    args = parser.parse_args(argv)
    missing = [name for name in FILES if not (args.reports / name).is_file()]
    if missing:
        print(f"error: {args.reports}: missing {', '.join(missing)} (run the report stage there first)", file=sys.stderr)
        return 2
    for source, target in FILES.items():
        text = (args.reports / source).read_bytes()
        if source == "table1.md":
            text = text.replace(b"(figures/sim_error_by_k.png)", f"({FILES['figures/sim_error_by_k.png']})".encode())
            text = text.replace(b"(figures/sim_forecasts.png)", f"({FILES['figures/sim_forecasts.png']})".encode())
        tmp = args.into / f".{target}.tmp"
        tmp.write_bytes(text)
        tmp.replace(args.into / target)
    section = (args.into / FILES["table1.md"]).read_text(encoding="utf-8").split("## What the numbers say", 1)
    print(section[1].split("\n## ", 1)[0].strip() if len(section) == 2 else "(no verdict section)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
