"""Stage report: metrics of every run → reports/ (tables, figures)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from elastic_context.reports import real, sim


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--metrics-dir", type=Path, default=Path("metrics/train_real"))
    parser.add_argument("--sim-metrics-dir", type=Path, default=Path("metrics/train_sim"))
    parser.add_argument("--out", type=Path, default=Path("reports"))
    args = parser.parse_args(argv)
    summary = real.write_report(args.metrics_dir, args.out)
    table = sim.write_report(args.sim_metrics_dir, args.out)
    if not summary["rows"] or not table["rows"]:
        print(f"report: error: no run metrics under {args.metrics_dir} or {args.sim_metrics_dir}", file=sys.stderr)
        return 1
    print(f"report: {len(summary['rows'])} n_EC values → {args.out}/real_nec.md; "
          f"{len(table['rows'])} GNN variants → {args.out}/table1.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
