"""The results at a glance, as a reader meets them: the table at the top of README.md and of
reports/index.html. Every number in it is the one a report JSON holds, and every word is what
verdicts.py returns for that comparison, computed here again from the committed per-run results."""

import asyncio
import base64
import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from browser import Browser
from elastic_context import verdicts as v
from elastic_context.config import load_params
from elastic_context.reports import glance, real, sim, sim_to_real

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "reports"
GLANCE = json.loads((REPORTS / "glance.json").read_text(encoding="utf-8"))


def readme_rows() -> list[list[str]]:
    """The glance table of README.md, a list of cells per row: its block only, within the first 40 lines."""
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()[:40]
    block = lines[lines.index(glance.BEGIN):lines.index(glance.END)]
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in block
            if line.startswith("| ") and not line.startswith("| claim")]


class TableCells(HTMLParser):
    """The cells of the first <table> of a page, as text."""

    def __init__(self):
        super().__init__()
        self.rows, self.tables, self.cell = [], 0, None

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables += 1
        elif self.tables == 1 and tag == "tr":
            self.rows.append([])
        elif self.tables == 1 and tag == "td":
            self.cell = ""

    def handle_endtag(self, tag):
        if tag == "td" and self.cell is not None:
            self.rows[-1].append(self.cell.strip())
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell += data


def index_rows() -> list[list[str]]:
    parser = TableCells()
    parser.feed((REPORTS / "index.html").read_text(encoding="utf-8"))
    return [row for row in parser.rows if row]


def value_at(source: dict):
    value = json.loads((ROOT / source["file"]).read_text(encoding="utf-8"))
    for step in source["path"]:
        value = value[int(step)] if isinstance(value, list) else value[step]
    return value


def test_the_readme_carries_the_reports_glance_in_its_first_40_lines_with_the_provenance_line():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text[text.index(glance.BEGIN):text.index(glance.END) + len(glance.END)]
    assert block == glance.readme_block((REPORTS / "glance.md").read_text(encoding="utf-8"))
    first = "\n".join(text.splitlines()[:40])
    assert glance.END in first and glance.provenance_line(GLANCE["provenance"]) in first
    keys = [row["key"] for row in GLANCE["rows"]]
    for needed in ("table1_force", "table1_oracle", "fig6b_mlp", "fig6b_ec_curve", "fig6b_no_ec", "pull_sim_rate",
                   "pull_real_rate", "sim_to_real_mlp", "sim_to_real_ec_curve"):
        assert needed in keys, needed
    assert "The paper's MLP does not reproduce Fig. 6b here" in first or "The paper's MLP reproduces Fig. 6b" in first


@pytest.mark.parametrize("where", ["README.md", "reports/index.html"])
def test_every_number_of_the_glance_is_the_one_its_report_json_holds(where):
    shown = readme_rows() if where == "README.md" else index_rows()
    assert len(shown) == len(GLANCE["rows"])
    for cells, row in zip(shown, GLANCE["rows"]):
        claim, paper, ours, interval, textiles, word = cells[:6]
        assert claim == re.sub(r"[`*]", "", row["claim"]) if where != "README.md" else claim == row["claim"]
        assert (ours, interval, int(textiles)) == (row["ours"], row["interval"], row["textiles"])
        figures = re.findall(r"\d+(?:\.\d+)?", f"{ours} {interval} {textiles}")
        for source in row["sources"]:
            assert glance.number(source["format"], value_at(source)).removesuffix(" %") in figures, (row["key"], source)
        assert word.strip("*") == row["word"]


def recomputed_words() -> dict[str, str]:
    """Each row's word, from verdicts.py on the committed per-run results (and the pull stage's verdicts)."""
    params = load_params(ROOT / "params.yaml")
    alpha, margin = params.verdicts.alpha, params.verdicts.margin_ratio
    runs = sim.collect(ROOT / "results/train_sim", params.train_sim.variants, params.train_sim.seeds)
    split = params.train_real.splits[0]
    summary = real.summarize(real.collect(ROOT / "results/train_real", split, params.train_real.models,
                                          params.train_real.n_ec, params.train_real.seeds_of(split)), alpha, margin)
    larger = {model: {n: x for n, x in summary["families"][f"{model}/vs_nec1"]["verdicts"].items() if n >= 2}
              for model in ("mlp", "ec_curve")}
    headline = json.loads((REPORTS / "pull_headline.json").read_text(encoding="utf-8"))
    real_key = max(headline["real"], key=lambda name: headline["real"][name]["n_ec"])
    transfer = sim_to_real.summarize(json.loads((ROOT / "results/sim_to_real.json").read_text(encoding="utf-8")),
                                     real.collect(ROOT / "results/train_real", "stitch", params.train_real.models,
                                                  params.train_real.n_ec, params.train_real.seeds_of("stitch")),
                                     alpha, margin)["families"]
    return {
        "table1_force": v.claim_word(sim.compare(runs, "ec1", "baseline", alpha, margin), v.LOWER),
        "table1_oracle": v.claim_word(sim.compare(runs, "ec1", "oracle", alpha, margin), v.ALIKE),
        "table1_graph": v.claim_word(sim.compare(runs, "ec1", "baseline", alpha, margin, "graph_mse"), v.ALIKE),
        "fig6b_mlp": v.family_word(larger["mlp"], v.LOWER),
        "fig6b_ec_curve": v.family_word(larger["ec_curve"], v.LOWER),
        "fig6b_no_ec": v.claim_word(summary["families"]["mlp/vs_nec1"]["verdicts"][0], v.HIGHER),
        "ec_curve_vs_cubic": v.family_word(summary["families"]["ec_curve/within_vs_pchip_reference"]["verdicts"], v.LOWER),
        "pull_sim_rate": v.rate_word(glance.rate_from_json(headline["sim"]["rate"])),
        "pull_sim_efficiency": v.efficiency_word(glance.efficiency_from_json(headline["sim"]["efficiency"])),
        "pull_real_rate": v.rate_word(glance.rate_from_json(headline["real"][real_key]["rate"])),
        "pull_real_efficiency": v.efficiency_word(glance.efficiency_from_json(headline["real"][real_key]["efficiency"])),
        **{f"sim_to_real_{model}": v.family_word(transfer[f"{model}/sim_vs_real_trained"]["verdicts"], v.HIGHER)
           for model in ("mlp", "ec_curve")},
    }


def test_every_word_of_the_glance_is_what_the_verdicts_module_returns_for_its_comparison():
    words = recomputed_words()
    assert {cells[5].strip("*") for cells in readme_rows()} <= {v.REPRODUCED, v.NOT_REPRODUCED, v.CONTRADICTED, v.UNDECIDED}
    assert {row["key"]: cells[5].strip("*") for row, cells in zip(GLANCE["rows"], readme_rows())} == words
    assert {row["key"]: cells[5].strip("*") for row, cells in zip(GLANCE["rows"], index_rows())} == words


def test_no_generated_sentence_carries_more_than_three_p_values_nor_a_table_a_level_of_zero():
    texts = {"README.md": (ROOT / "README.md").read_text(encoding="utf-8"),
             **{p.name: p.read_text(encoding="utf-8") for p in REPORTS.glob("*.md")}}
    for name, text in texts.items():
        for sentence in re.split(r"(?<=[.!?])\s+(?=[A-Z*-])|\n", text):
            assert len(re.findall(r"\bp = \d", sentence)) <= 3, (name, sentence[:200])
        for line in text.splitlines():
            if line.startswith("|"):
                cells = [c.strip() for c in line.strip("|").split("|")]
                assert "± 0.00" not in line or "(each seed)" in line, (name, line)
                if "level" in texts[name] and len(cells) == 8 and cells[6] == "0":
                    pytest.fail(f"{name}: a Holm level of 0: {line}")
                if "too few" in line:
                    assert not re.search(r"\bp = \d", line), (name, line)


def test_a_chromium_screenshot_of_the_page_shows_the_glance_table_above_the_first_figure(tmp_path):
    async def look():
        browser = Browser(tmp_path / "profile")
        try:
            await browser.connect()
            await browser.open((REPORTS / "index.html").as_uri())
            await browser.wait_for_text("results at a glance")
            boxes = await browser.evaluate(
                "(() => { const t = document.querySelector('table').getBoundingClientRect();"
                " const f = document.querySelector('img').getBoundingClientRect();"
                " return {tableTop: t.top, tableBottom: t.bottom, figureTop: f.top,"
                " rows: document.querySelector('table').rows.length}; })()")
            shot = await browser.call("Page.captureScreenshot", session=True, format="png")
            return boxes, base64.b64decode(shot["data"])
        finally:
            await browser.close()

    boxes, png = asyncio.run(look())
    (tmp_path / "index.png").write_bytes(png)
    assert png.startswith(b"\x89PNG") and len(png) > 10_000
    assert boxes["rows"] == len(GLANCE["rows"]) + 1  # its header and one row per claim
    assert 0 <= boxes["tableTop"] < 1200  # on the first screen of a 1600 × 1200 window
    assert boxes["tableBottom"] <= boxes["figureTop"]
