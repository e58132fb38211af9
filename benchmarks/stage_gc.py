"""What a stage saves by holding and freezing its collector: the tiny pipeline's stages, as committed and not.

    python benchmarks/stage_gc.py [--rounds 3] [--out benchmarks/records/stage_gc.json]

In a copy of the project with the tiny profile's params, every stage's command runs in the
pipeline's order from no outputs (a round first removes what the stages write and the MLflow
store), as the tests' tiny pipeline is first built: once with the code as it is (a stage's process
holds the cyclic collector while it imports, `stage_main` and a pool's workers freeze what the
imports made) and once with `gc.disable` and `gc.freeze` made no-ops in every Python process of the
stage (a `sitecustomize` on PYTHONPATH, which a pool's server and workers import too; the other way
gets an empty one), so that the collector runs as Python's default. The ways alternate over
`--rounds`. Each stage gives its wall and the CPU the whole machine spent meanwhile (/proc/stat, so
that a pool's workers count too); the claims are the ratios of the medians, left alone / as
committed, per stage and for the pipeline. Prints a table and, as its last line, JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from elastic_context.config import profile_params
from elastic_context.io import write_json_atomic
from elastic_context.tracking import machine

ROOT = Path(__file__).resolve().parents[1]
WAYS = {"as committed": "", "collector left alone": "import gc\ngc.disable = gc.freeze = lambda: None\n"}


def machine_cpu_s() -> float:
    with open("/proc/stat") as stat:  # CPU seconds the whole machine has spent, idle and I/O wait aside
        ticks = [int(value) for value in stat.readline().split()[1:8]]
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")


def tiny_project(directory: Path) -> Path:
    """The tracked files, the tiny profile's params, the recordings read where the project's import points."""
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True,
                            check=True).stdout.split("\0")
    project = directory / "project"
    for relative in filter(None, listed):
        if (ROOT / relative).is_file():
            (project / relative).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / relative, project / relative)
    merged, _ = profile_params("tiny", ROOT / "params.yaml", ROOT / "profiles")
    source = yaml.safe_load((ROOT / "data/raw/stitch-by-stitch.dvc").read_text())["deps"][0]["path"]
    merged["real"]["source_dir"] = str((ROOT / "data/raw" / source).resolve())
    (project / "params.yaml").write_text(yaml.safe_dump(merged, sort_keys=False))
    return project


def stage_outputs(project: Path) -> dict[str, list[str]]:
    """Each stage (in dvc.yaml's order, the pipeline's) and the paths it writes."""
    stages = yaml.safe_load((project / "dvc.yaml").read_text())["stages"]
    written = {}
    for name, stage in stages.items():
        entries = [e for kind in ("outs", "metrics", "plots") for e in stage.get(kind, [])]
        written[name] = [e if isinstance(e, str) else next(iter(e)) for e in entries]
    return written


def one_round(project: Path, outputs: dict[str, list[str]], site: Path) -> dict[str, tuple[float, float]]:
    """(wall s, machine CPU s) of each stage, the pipeline run from no outputs and a new store."""
    for paths in outputs.values():
        for relative in paths:
            target = project / relative
            shutil.rmtree(target) if target.is_dir() else target.unlink(missing_ok=True)
    (project / "mlflow.db").unlink(missing_ok=True)
    env = {**os.environ, "PYTHONPATH": f"{site}{os.pathsep}src",
           "MLFLOW_TRACKING_URI": f"sqlite:///{project / 'mlflow.db'}"}
    costs = {}
    for stage in outputs:
        cpu, started = machine_cpu_s(), time.perf_counter()
        subprocess.run([sys.executable, "-m", f"elastic_context.stages.{stage}"], cwd=project, env=env, check=True,
                       stdout=subprocess.DEVNULL)
        costs[stage] = (time.perf_counter() - started, machine_cpu_s() - cpu)
    return costs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    rounds: dict[str, list[dict[str, tuple[float, float]]]] = {way: [] for way in WAYS}
    with tempfile.TemporaryDirectory() as scratch:
        project = tiny_project(Path(scratch))
        outputs = stage_outputs(project)
        sites = {}
        for index, (way, code) in enumerate(WAYS.items()):
            sites[way] = Path(scratch) / f"site{index}"
            sites[way].mkdir()
            (sites[way] / "sitecustomize.py").write_text(code)
        for number in range(args.rounds):
            for way in WAYS:
                rounds[way].append(one_round(project, outputs, sites[way]))
                spent = sum(cpu for _, cpu in rounds[way][-1].values())
                print(f"round {number + 1}/{args.rounds}, {way}: CPU {spent:.1f} s", flush=True)
    median = {way: {stage: [statistics.median(r[stage][i] for r in values) for i in (0, 1)] for stage in outputs}
              for way, values in rounds.items()}
    committed, alone = median["as committed"], median["collector left alone"]
    print("| stage | CPU s, as committed | CPU s, collector left alone | left alone / committed |")
    print("|---|---:|---:|---:|")
    for stage in outputs:
        ratio = alone[stage][1] / committed[stage][1]
        print(f"| {stage} | {committed[stage][1]:.2f} | {alone[stage][1]:.2f} | {ratio:.2f}× |")
    total = {way: [sum(m[stage][i] for stage in outputs) for i in (0, 1)] for way, m in median.items()}
    result = {"machine": machine.cpu_description(), "cores": os.cpu_count(), "rounds": rounds,
              "cpu_ratio": {stage: alone[stage][1] / committed[stage][1] for stage in outputs},
              "pipeline_cpu_ratio": total["collector left alone"][1] / total["as committed"][1],
              "pipeline_wall_ratio": total["collector left alone"][0] / total["as committed"][0]}
    print(f"the pipeline's stages, left alone / as committed: CPU {result['pipeline_cpu_ratio']:.2f}×, "
          f"wall {result['pipeline_wall_ratio']:.2f}×")
    if args.out is not None:
        write_json_atomic(args.out, result)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
