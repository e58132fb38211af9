"""studies/table1_paper (the training-budget sweep): both readings of baseline/ec1 per budget, by hand."""

import json
import math
from pathlib import Path

import studies.table1_paper.__main__ as budget


def run(variant, seed, by_budget):
    return {"variant": variant, "seed": seed,
            "by_budget": {str(b): {"best_epoch": b - 1, "force_mse": dict(zip(("30", "90"), mse)), "graph_mse": {}}
                          for b, mse in by_budget.items()}}


ROWS = [run("baseline", 0, {50: (4.0, 16.0), 150: (1.0, 4.0)}), run("ec1", 0, {50: (1.0, 1.0), 150: (0.25, 1.0)}),
        run("baseline", 1, {50: (9.0, 1.0), 150: (9.0, 1.0)}), run("ec1", 1, {50: (1.0, 1.0), 150: (1.0, 0.25)})]


def test_each_budget_gives_the_ratio_of_mean_mses_and_of_mean_root_mses_over_the_same_pairs():
    at_50, at_150 = budget.summarize(ROWS, [50, 150])
    assert at_50["pairs"] == 4 and at_50["seeds"] == [0, 1]
    assert math.isclose(at_50["mse_ratio"]["ratio"], (30 / 4) / 1.0)  # baseline 4 + 16 + 9 + 1, ec1 all 1
    assert math.isclose(at_50["rms_ratio"]["ratio"], ((2 + 4 + 3 + 1) / 4) / 1.0)
    assert math.isclose(at_150["mse_ratio"]["ratio"], (15 / 4) / (2.5 / 4))
    assert math.isclose(at_150["rms_ratio"]["ratio"], ((1 + 2 + 3 + 1) / 4) / ((0.5 + 1 + 1 + 0.5) / 4))
    assert at_50["mse_ratio"]["ci95_low"] <= at_50["mse_ratio"]["ratio"] <= at_50["mse_ratio"]["ci95_high"]
    assert at_150["best_epochs"] == {"baseline": [149, 149], "ec1": [149, 149]}
    assert at_50["ec1_wins"] == 3  # the pair (seed 1, k 90) is a tie


def test_a_budget_with_only_one_variant_scored_is_left_out_and_the_table_has_a_row_per_budget():
    rows = ROWS + [run("baseline", 2, {50: (1.0, 1.0), 150: (1.0, 1.0)})]  # no ec1 for seed 2: not paired
    summary = budget.summarize(rows, [50, 150])
    assert [row["pairs"] for row in summary] == [4, 4]
    table = budget.markdown(summary).splitlines()
    assert len(table) == 2 + 2 and table[2].startswith("| 50 | 4 | 7.500 | 1.0000 | 7.50×")


def committed_runs():
    root = Path(__file__).resolve().parents[1]
    rows = [json.loads(line) for line in (root / "studies" / "table1_paper" / "table1_budget.jsonl").read_text().splitlines()]
    return root, rows, budget.summarize(rows, [50, 150, 500])


def test_the_committed_findings_and_readme_summary_are_what_the_committed_runs_give():
    root, rows, summary = committed_runs()
    doc = (root / "studies" / "table1_paper" / "table1_paper.md").read_text()
    block = doc.split(budget.SECTION_BEGIN + "\n", 1)[1].split("\n" + budget.SECTION_END, 1)[0]
    assert block == budget.findings(rows, summary, [0, 1, 2])
    assert budget.readme_paragraph(summary, [0, 1, 2]) in (root / "studies" / "table1_paper" / "README.md").read_text()


def words(text: str) -> str:
    return " ".join(text.split())


def test_the_findings_follow_the_numbers_not_the_other_way_round():
    _, rows, summary = committed_runs()
    last = summary[-1]
    below_bar = {**last, "ec1_force_mse": budget.EC1_BAR / 2}
    above_bar = {**last, "ec1_force_mse": budget.EC1_BAR * 2}
    assert "at or below the 0.015 N²" in budget.findings(rows, summary[:-1] + [below_bar], [0, 1, 2])
    assert "above the 0.015 N²" in budget.findings(rows, summary[:-1] + [above_bar], [0, 1, 2])
    no_gap = {**last, "mse_ratio": {"ratio": 1.1, "ci95_low": 0.9, "ci95_high": 1.3, "pairs": last["pairs"]}}
    assert "EC does not separate clearly" in words(budget.readme_paragraph(summary[:-1] + [no_gap], [0, 1, 2]))
    assert "by less than the paper reports (its ratio lies above our interval)" in words(
        budget.readme_paragraph(summary[:-1] + [no_gap], [0, 1, 2]))
    assert "consistent with the paper's ratio (inside our interval)" in words(budget.readme_paragraph(summary, [0, 1, 2]))
    only_seed0 = [{**row, "seeds": [0]} for row in summary]
    assert "on 1 of 3 seeds so far" in words(budget.readme_paragraph(only_seed0, [0, 1, 2]))
    assert "so far" not in words(budget.readme_paragraph([{**row, "seeds": [0, 1, 2]} for row in summary], [0, 1, 2]))


def test_sigterm_stops_the_spawned_workers_with_the_sweep(tmp_path):
    """A killed sweep (a session's end sends SIGTERM) takes its pool's workers with it."""
    import os
    import signal
    import subprocess
    import sys
    import time

    # The SIGTERM comes once the worker is in its task: a pool terminated while its idle worker waits for
    # a task not yet sent hangs in CPython (the worker holds the queue's lock that Pool.terminate takes).
    script = tmp_path / "sweep.py"
    script.write_text(
        "import multiprocessing, pathlib, sys, time\n"
        f"sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r})\n"
        "import studies.table1_paper.__main__ as module\n"
        "def sleep_once_started(marker):\n"
        "    pathlib.Path(marker).touch()\n"
        "    time.sleep(120)\n"
        "if __name__ == '__main__':\n"
        "    module.exit_on_sigterm()\n"
        "    with multiprocessing.get_context('spawn').Pool(1) as pool:\n"
        "        waiting = pool.map_async(sleep_once_started, [sys.argv[1]])\n"
        "        while not pathlib.Path(sys.argv[1]).exists():\n"
        "            time.sleep(0.05)\n"
        "        print(' '.join(str(worker.pid) for worker in pool._pool), flush=True)\n"
        "        waiting.get()\n")
    sweep = subprocess.Popen([sys.executable, str(script), str(tmp_path / "started")], stdout=subprocess.PIPE,
                             text=True)
    workers = [int(pid) for pid in sweep.stdout.readline().split()]
    sweep.send_signal(signal.SIGTERM)
    assert sweep.wait(timeout=60) == 128 + signal.SIGTERM

    def alive(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True

    deadline = time.monotonic() + 30
    while any(map(alive, workers)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert workers and not any(map(alive, workers))
