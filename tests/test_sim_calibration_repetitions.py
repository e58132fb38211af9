"""studies/sim_calibration_repetitions: one and two fold repetitions on the shared plans, by hand."""

import pytest

import studies.sim_calibration_repetitions.__main__ as repetitions


def row(seed, textile, best, efficiency, violation=False):
    return {"seed": seed, "textile": textile, "best": best, "efficiency": efficiency, "violation": violation}


def detail(plans: dict) -> dict:
    return {"sim": {"ec1": {"2 N": {plan: {"rows": rows, "margin_n": 0.1} for plan, rows in plans.items()}}}}


ONE = detail({"alpha0.05": [row(0, "k20", 10, 0.9), row(1, "k40", 20, 0.0, violation=True)]})
TWO = detail({"alpha0.025": [row(0, "k20", 10, 0.8), row(1, "k40", 20, 0.5), row(5, "k60", 5, 1.0)],
              "alpha0.05": [row(0, "k20", 10, 1.0), row(1, "k40", 20, 0.0, violation=True),
                            row(5, "k60", 5, 0.0, violation=True)]})


def test_the_shared_plans_are_the_first_details_and_every_plan_of_the_second_counts_apart():
    (ec1,) = repetitions.compare(ONE, TWO)
    assert ec1["shared_plans"] == 2 and ec1["all_plans"] == 3
    default, guaranteed, two_at_5 = (ec1["shared"][label] for label, _, _ in repetitions.SCHEMES)
    assert (default["violations"], default["median_efficiency"]) == (1, pytest.approx(0.45))
    assert (guaranteed["violations"], guaranteed["median_efficiency"]) == (0, pytest.approx(0.65))
    assert (two_at_5["violations"], two_at_5["median_efficiency"]) == (1, pytest.approx(0.5))
    assert ec1["all"]["two repetitions, α = 2.5 %"]["violations"] == 0
    assert ec1["all"]["two repetitions, α = 5 %"]["violations"] == 2
    assert (ec1["guaranteed_more_efficient"], ec1["guaranteed_less_efficient"]) == (1, 1)  # +0.5 on k40, −0.1 on k20
    assert "0 / 2 at 65%" in repetitions.markdown([ec1])


def test_details_whose_shared_plans_differ_are_refused():
    other = detail({plan: [dict(r, best=r["best"] + 1) for r in rows]
                    for plan, rows in ((p, e["rows"]) for p, e in TWO["sim"]["ec1"]["2 N"].items())})
    with pytest.raises(SystemExit, match="differently"):
        repetitions.compare(ONE, other)
