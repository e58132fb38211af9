"""A stage's entry (stages/entry.py): run as its own process it freezes what its imports made and,
once its work is done, everything; called in-process with arguments it leaves the caller's collector alone."""

from __future__ import annotations

import argparse
import gc
import json
import subprocess
import sys

from elastic_context.errors import ElasticContextError
from elastic_context.stages.entry import EXIT_STAGE_ERROR, stage_main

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
