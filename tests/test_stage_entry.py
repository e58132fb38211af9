"""A stage's entry (stages/entry.py): a stage run as its own process holds the cyclic collector while it
imports, freezes what its imports made and, once its work is done, everything; called in-process with
arguments it leaves the caller's collector alone."""

from __future__ import annotations

import argparse
import ast
import gc
import json
import subprocess
import sys
from pathlib import Path

import yaml

from elastic_context.errors import ElasticContextError
from elastic_context.stages.entry import EXIT_STAGE_ERROR, stage_main, started_as_a_stage

ROOT = Path(__file__).resolve().parents[1]

OWN_PROCESS = """
import gc, json, sys
from elastic_context.stages.entry import stage_main
import argparse

class Cycle:
    pass

seen = {}

def work(args):
    seen["frozen_at_work"] = gc.get_freeze_count()
    cycle = Cycle()
    cycle.itself = cycle
    del cycle
    seen["collected_in_work"] = gc.collect()  # what the work makes is still collected
    return "done"

sys.argv = ["a-stage"]
code = stage_main("a-stage", argparse.ArgumentParser(), None, work)
seen["left_unfrozen"] = len(gc.get_objects())
print(json.dumps({"code": code, **seen}))
"""


def test_a_stage_in_its_own_process_freezes_its_imports_and_at_the_end_everything():
    done = subprocess.run([sys.executable, "-c", OWN_PROCESS], capture_output=True, text=True, check=True)
    lines = done.stdout.splitlines()
    assert lines[0] == "done"
    seen = json.loads(lines[-1])
    assert seen["code"] == 0
    assert seen["frozen_at_work"] > 1000  # the interpreter's and the imports' objects, not one by one
    assert seen["collected_in_work"] >= 1  # the cycle made during the work
    assert seen["left_unfrozen"] < 100  # after the work: nothing for the exit's collection to go over


def test_called_in_process_with_arguments_a_stage_leaves_the_callers_collector_as_it_is():
    before, seen = gc.get_freeze_count(), []

    def work(args):
        seen.append(gc.get_freeze_count())
        return "done"

    def failing(args):
        raise ElasticContextError("params.yaml: train_sim.seeds: empty list")

    assert stage_main("a-stage", argparse.ArgumentParser(), [], work) == 0
    assert stage_main("a-stage", argparse.ArgumentParser(), [], failing) == EXIT_STAGE_ERROR
    assert seen == [before] and gc.get_freeze_count() == before


def test_a_stage_is_what_an_interpreter_runs_with_dash_m_on_a_stage_module():
    assert started_as_a_stage(["python", "-m", "elastic_context.stages.pull"])
    assert started_as_a_stage(["/venv/bin/python", "-X", "importtime", "-m", "elastic_context.stages.train_sim", "--x"])
    assert not started_as_a_stage(["python", "-m", "pytest", "tests/test_stage_entry.py"])
    assert not started_as_a_stage(["python", "-m", "elastic_context", "runs"])  # the CLI
    assert not started_as_a_stage(["python", "-c", "import elastic_context.stages.pull"])
    assert not started_as_a_stage(["python", "-m"])


def test_this_process_is_no_stage_and_its_collector_runs():
    assert not started_as_a_stage(sys.orig_argv) and gc.isenabled()


def test_every_stage_module_imports_the_entry_before_anything_but_the_standard_library():
    """Else a framework's import would run before the entry holds the collector."""
    standard = set(sys.stdlib_module_names) | {"__future__"}
    for name, stage in yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"].items():
        module = stage["cmd"].split("-m ", 1)[1].split()[0]
        tree = ast.parse((ROOT / "src" / Path(*module.split("."))).with_suffix(".py").read_text())
        imported = [node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
                    for node in tree.body if isinstance(node, (ast.Import, ast.ImportFrom))]
        first = next(i for i, top in enumerate(imported) if top.split(".")[0] not in standard)
        assert imported[first] == "elastic_context.stages.entry", (name, imported[first])
