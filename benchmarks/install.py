"""A new venv's test install, before compiling: pip against uv (the Makefile's way), both from cold caches.

    python benchmarks/install.py [--rounds 2] [--out benchmarks/records/install_uv.json]

Each way makes a venv of its own in a scratch folder and installs `-c requirements.lock -e '.[test]'`
into it, with a cache folder of its own that starts empty, as on a machine that never installed:
- pip: `python -m venv`, then `pip install --no-compile` (the Makefile's way before);
- uv: `python -m venv`, `pip install uv`, then `tools/uv_install.py` (the Makefile's way now).
The ways alternate over `--rounds`, so the machine's drifting speed falls on both. The claim is the
ratio of the medians, pip / uv, of the wall; the CPU is the children's user and system time. Both
venvs must then hold the same distributions at the same versions, or the run fails. Byte-compiling,
the same for both (the Makefile's COMPILE), is not timed. Prints a table and, as its last line, JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from elastic_context.io import write_json_atomic
from elastic_context.tracking import machine

ROOT = Path(__file__).resolve().parents[1]
PYTHON = "python3.11"
UV = "uv==0.13.15"


def steps(way: str, venv: Path, cache: Path) -> list[list[str]]:
    pip = [str(venv / "bin" / "pip"), "install", "--quiet", "--cache-dir", str(cache)]
    make_venv = [PYTHON, "-m", "venv", str(venv)]
    if way == "pip":
        return [make_venv, pip + ["--no-compile", "-c", "requirements.lock", "-e", ".[test]"]]
    return [make_venv, pip + [UV],
            [str(venv / "bin" / "python"), "tools/uv_install.py", "--quiet", "--cache-dir", str(cache),
             "-c", "requirements.lock", "-e", ".[test]"]]


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def installed(venv: Path) -> dict[str, str]:
    """Every distribution in the venv but the project, pip and uv, by canonical name."""
    listing = subprocess.run([str(venv / "bin" / "python"), "-c",
                              "import json, importlib.metadata as m; "
                              "print(json.dumps({d.metadata['Name']: d.version for d in m.distributions()}))"],
                             capture_output=True, text=True, check=True).stdout
    names = {re.sub(r"[-_.]+", "-", name).lower(): version for name, version in json.loads(listing).items()}
    return {name: version for name, version in names.items() if name not in ("elastic-context", "pip", "uv")}


def one_round(way: str, scratch: Path) -> tuple[float, float, dict[str, str]]:
    venv, cache = scratch / f"venv-{way}", scratch / f"cache-{way}"
    cpu, started = children_cpu_s(), time.perf_counter()
    for command in steps(way, venv, cache):
        subprocess.run(command, cwd=ROOT, check=True, env={**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"})
    return time.perf_counter() - started, children_cpu_s() - cpu, installed(venv)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    rounds: dict[str, list[tuple[float, float]]] = {"pip": [], "uv": []}
    contents = {}
    for index in range(args.rounds):
        for way in ("pip", "uv"):
            with tempfile.TemporaryDirectory(prefix=f"install-{way}-") as scratch:
                wall, cpu, contents[way] = one_round(way, Path(scratch))
            rounds[way].append((wall, cpu))
            print(f"round {index + 1}/{args.rounds} {way:>3}: {wall:6.1f} s wall, {cpu:6.1f} s CPU", flush=True)
        if contents["pip"] != contents["uv"]:
            differ = sorted(set(contents["pip"].items()) ^ set(contents["uv"].items()))
            sys.exit(f"install.py: pip and uv installed different versions: {differ}")
    medians = {way: {"wall_s": statistics.median(w for w, _ in values), "cpu_s": statistics.median(c for _, c in values)}
               for way, values in rounds.items()}
    result = {"machine": machine.cpu_description(), "cores": os.cpu_count(), "date": time.strftime("%Y-%m-%d"), "rounds": rounds, "medians": medians,
              "distributions": len(contents["uv"]),
              "pip_over_uv_wall": medians["pip"]["wall_s"] / medians["uv"]["wall_s"],
              "pip_over_uv_cpu": medians["pip"]["cpu_s"] / medians["uv"]["cpu_s"]}
    print(f"median wall: pip {medians['pip']['wall_s']:.1f} s, uv {medians['uv']['wall_s']:.1f} s: "
          f"{result['pip_over_uv_wall']:.2f}x; the same {len(contents['uv'])} distributions at the same versions")
    if args.out:
        write_json_atomic(args.out, result)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
