"""What calibrating the real pulls costs the pipeline: the train_real stage and the pull stage's
real-textile part, wall time, without and with the calibrated runs, side by side in one sitting.

    python benchmarks/real_calibration_cost.py [--repeats 1] [--out benchmarks/records/real_calibration_cost.json]

Each measurement is a fresh subprocess on an empty output tree and its own SQLite MLflow store, run
alone: `python -m elastic_context.stages.train_real` training every run of params.yaml (once with
`train_real.calibrated_n_ec: []`, no calibrated run, once as params.yaml has it), then the pull
stage's `real_results` on those models. The two settings alternate, `--repeats` times. Prints a
table and writes the JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
PULL_REAL = ("import sys, time; from pathlib import Path; from elastic_context.config import load_params; "
             "from elastic_context.stages.pull import real_results; p = Path(sys.argv[1]); s = time.monotonic(); "
             "real_results(load_params(p / 'params.yaml'), Path('data/real/dataset.h5'), p / 'models', p / 'results'); "
             "print(time.monotonic() - s)")


def measure(calibrated: bool, scratch: Path) -> dict:
    params = yaml.safe_load((ROOT / "params.yaml").read_text(encoding="utf-8"))
    if not calibrated:
        params["train_real"]["calibrated_n_ec"] = []
    scratch.mkdir(parents=True)
    (scratch / "params.yaml").write_text(yaml.safe_dump(params), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MLFLOW_TRACKING_URI": f"sqlite:///{scratch / 'mlflow.db'}"}
    command = [sys.executable, "-m", "elastic_context.stages.train_real", "--params", str(scratch / "params.yaml"),
               "--metrics-dir", str(scratch / "metrics"), "--model-dir", str(scratch / "models"),
               "--results-dir", str(scratch / "results"), "--runs-dir", str(scratch / "runs")]
    start = time.monotonic()
    subprocess.run(command, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    train_real = time.monotonic() - start
    start = time.monotonic()
    inner = subprocess.run([sys.executable, "-c", PULL_REAL, str(scratch)], cwd=ROOT, env=env, check=True,
                           capture_output=True, text=True)
    pull_process = time.monotonic() - start
    return {"calibrated": calibrated, "train_real_s": train_real, "pull_real_s": float(inner.stdout.split()[-1]),
            "pull_real_process_s": pull_process}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "records" / "real_calibration_cost.json")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(args.repeats):
            for calibrated in (False, True):
                print(f"repeat {repeat + 1}/{args.repeats}, calibrated={calibrated} …", flush=True)
                rows.append(measure(calibrated, Path(tmp) / f"{repeat}-{calibrated}"))
                print(f"  train_real {rows[-1]['train_real_s']:.0f} s, pull (real part) {rows[-1]['pull_real_s']:.1f} s",
                      flush=True)
    mean = lambda flag, key: sum(r[key] for r in rows if r["calibrated"] == flag) / args.repeats  # noqa: E731
    extra = {key: mean(True, key) - mean(False, key) for key in ("train_real_s", "pull_real_s")}
    result = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores", "rows": rows,
              "extra_s": extra, "extra_total_s": sum(extra.values())}
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print("| calibrated runs | train_real [s] | pull, real part [s] |\n|---|---:|---:|")
    for flag in (False, True):
        print(f"| {'as params.yaml' if flag else 'none'} | {mean(flag, 'train_real_s'):.0f} | {mean(flag, 'pull_real_s'):.1f} |")
    print(f"extra: {result['extra_total_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
