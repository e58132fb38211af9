"""benchmarks/table1_budget.py: both readings of baseline/ec1 per budget, by hand."""

import importlib.util
import math
from pathlib import Path

SPEC = importlib.util.spec_from_file_location(
    "table1_budget", Path(__file__).resolve().parents[1] / "benchmarks" / "table1_budget.py")
budget = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(budget)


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
