"""Readable tables of the CLI's results, as `dvc exp show` prints its own: a header row, aligned
columns, a rule under the header. `--json` prints the whole result instead."""

from __future__ import annotations


def table(header: list[str], rows: list[list[str]]) -> str:
    """Columns left-aligned for text, right-aligned for numbers, two spaces apart."""
    widths = [max(len(cell) for cell in column) for column in zip(header, *rows)]
    numeric = [all(_is_number(row[i]) for row in rows) and bool(rows) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        return "  ".join(cell.rjust(w) if right else cell.ljust(w) for cell, w, right in zip(cells, widths, numeric)).rstrip()

    return "\n".join([line(header), "  ".join("─" * w for w in widths), *(line(row) for row in rows)])


def _is_number(cell: str) -> bool:
    try:
        float(cell.rstrip("%"))
    except ValueError:
        return cell == "—"
    return True


def _mse(aggregate: dict | None) -> str:
    return "—" if aggregate is None else f"{aggregate['mse_mean']:.3f}"


def evaluate_table(output: dict) -> str:
    """`real evaluate`: one row per (split, model, n_EC): the MSE on unseen and on seen textiles, and the
    share of the unseen textiles' frames beyond the models' training range."""
    rows = []
    for split, by_model in output.items():
        for model, by_nec in by_model.items():
            for n_ec, scored in sorted(by_nec.items(), key=lambda item: int(item[0])):
                unseen, seen = scored["unseen"], scored["seen"]
                beyond = "—" if unseen is None else f"{100 * unseen['beyond_fraction_mean']:.0f}%"
                rows.append([split, model, n_ec, str(scored["models"]), _mse(unseen),
                             "—" if unseen is None else str(unseen["pairs"]), _mse(seen),
                             "—" if seen is None else str(seen["pairs"]), beyond])
    header = ["split", "model", "n_EC", "models", "MSE unseen [N²]", "pairs", "MSE seen [N²]", "pairs",
              "beyond range (unseen)"]
    return table(header, rows)


def plan_table(output: dict) -> str:
    """`real plan`: the model and its margin, then one row per recording: the planned stop, the
    forecast peak up to it, and how the recorded force judges the plan."""
    margin = "∞ (never pulls)" if output["margin_n"] is None else f"{output['margin_n']:.3f} N"
    lines = [f"model {output['split']}/{output['model']} n_EC={output['n_ec']} seed {output['seed']}: force limit "
             f"{output['force_limit_n']:g} N, margin δ = {margin}, range guard {output['range_guard'].split(':')[0]}", ""]
    rows = []
    for name, plan in output["plans"].items():
        stop = plan["stop_actions"]
        peak = max(plan["forecast_n"][:stop]) if stop else 0.0
        judged = plan["judged_by_the_recorded_force"]
        rows.append([name, f"{plan['stop_strain']:.4f}", str(stop), f"{peak:.2f}",
                     "yes" if plan["stopped_at_range_edge"] else "no", "yes" if judged["violation"] else "no",
                     f"{100 * judged['efficiency']:.0f}%"])
    header = ["recording / trial", "stop strain", "actions", "forecast peak [N]", "at range edge", "violation",
              "efficiency"]
    return "\n".join([*lines, table(header, rows)])
