"""The results at a glance, as a reader meets them: the two tables at the top of README.md and of
reports/index.html. Every number in them is the one a report JSON holds; every word is what
reports/words.py gives the verdicts recomputed here from the committed per-run results; a row's
summary word follows the stated rule from its per-n_EC words; and each result has one word in
README.md, index.html and the report that states it."""

import asyncio
import base64
import importlib
import json
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

from browser import Browser
from elastic_context.config import load_params
from elastic_context.reports import glance, real, sim, sim_to_real
from elastic_context.reports import words as w
from elastic_context.stages import report as report_stage

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "reports"
GLANCE = json.loads((REPORTS / "glance.json").read_text(encoding="utf-8"))
ROWS = GLANCE["rows"]
HEADERS = {"| claim | paper |": glance.PAPER, "| finding | ours |": glance.BEYOND}


def markdown_tables(text: str) -> dict[str, list[list[str]]]:
    """{PAPER | BEYOND: the rows of that table as lists of cells} from a glance's Markdown."""
    tables, current = {}, None
    for line in text.splitlines():
        header = next((kind for start, kind in HEADERS.items() if line.startswith(start)), None)
        if header:
            current = tables.setdefault(header, [])
        elif current is not None and line.startswith("| ") and not line.startswith("|---"):
            current.append([cell.strip() for cell in line.strip().strip("|").split(" | ")])
        elif not line.startswith("|"):
            current = None
    return tables


def readme_block() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return text[text.index(glance.BEGIN):text.index(glance.END)]


class TableCells(HTMLParser):
    """The cells of every <table> of a page, as text, a list of rows per table."""

    def __init__(self):
        super().__init__()
        self.tables, self.cell = [], None

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables.append([])
        elif tag == "tr" and self.tables:
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self.cell = ""

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self.cell is not None:
            self.tables[-1][-1].append(self.cell.strip())
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell += data


def index_tables() -> dict[str, list[list[str]]]:
    parser = TableCells()
    parser.feed((REPORTS / "index.html").read_text(encoding="utf-8"))
    out = {}
    for table in parser.tables:
        head = "| " + " | ".join(table[0][:2]) + " |"
        for start, kind in HEADERS.items():
            if start.strip() == head.strip() and kind not in out:
                out[kind] = [row for row in table[1:] if row]
    return out


def plain(text: str) -> str:
    return re.sub(r"[`*]", "", re.sub(r"\[([^]]+)\]\([^)]+\)", r"\1", text))


def shown_cells(row: dict) -> list[str]:
    paper = [row["paper"]] if row["table"] == glance.PAPER else []
    verdict = f"**{row['word']}**" + (f": {row['because']}" if row["because"] else "")
    return [row["claim"], *paper, row["ours"], row["interval"], str(row["textiles"]), verdict,
            f"[{Path(row['link']).name}]({row['link']})"]


def value_at(source: dict):
    value = json.loads((ROOT / source["file"]).read_text(encoding="utf-8"))
    for step in source["path"]:
        value = value[int(step)] if isinstance(value, list) else value[step]
    return value


def test_the_readmes_first_screen_holds_both_tables_of_the_reports_glance_with_its_provenance():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text[text.index(glance.BEGIN):text.index(glance.END) + len(glance.END)]
    assert block == glance.readme_block((REPORTS / "glance.md").read_text(encoding="utf-8"))
    first = text.splitlines()[:45]
    assert glance.provenance_line(GLANCE["provenance"]) in first
    tables = markdown_tables("\n".join(first))
    assert len(tables[glance.PAPER]) == sum(r["table"] == glance.PAPER for r in ROWS)
    assert len(tables[glance.BEYOND]) == sum(r["table"] == glance.BEYOND for r in ROWS)
    keys = [row["key"] for row in ROWS]
    for needed in ("table1_force", "table1_oracle", "fig6b_mlp", "fig6b_ec_curve", "fig6b_no_ec", "pull_sim_rate",
                   "pull_real_rate", "sim_to_real_mlp", "sim_to_real_ec_curve", "sim_to_real_best"):
        assert needed in keys, needed
    # the paper's claims and ours apart: "reproduced" is a word of the paper's table only
    assert {r["table"] for r in ROWS if r["key"].startswith(("table1", "fig6b_mlp", "fig6b_no_ec"))} == {glance.PAPER}
    assert all(r["word"] in w.CLAIM_WORDS for r in ROWS if r["table"] == glance.PAPER)
    assert not any(re.search(r"\breproduced\b", r["word"] + r["because"]) for r in ROWS if r["table"] == glance.BEYOND)


@pytest.mark.parametrize("where", ["README.md", "reports/index.html"])
def test_every_number_and_word_of_the_glance_is_the_one_its_report_json_holds(where):
    tables = markdown_tables(readme_block()) if where == "README.md" else index_tables()
    for kind in (glance.PAPER, glance.BEYOND):
        rows = [r for r in ROWS if r["table"] == kind]
        assert len(tables[kind]) == len(rows)
        for cells, row in zip(tables[kind], rows):
            expected = shown_cells(row)
            if where == "README.md":  # its links relative to the repository root
                link = row["link"]
                expected[-1] = expected[-1].replace(f"]({link})", f"]({link[3:] if link.startswith('../') else 'reports/' + link})")
            else:
                expected = [plain(cell) for cell in expected]
            assert cells == expected, (where, row["key"])
            numbers = " ".join(expected[1:-2])
            figures = re.findall(r"\d+(?:\.\d+)?", numbers)
            for source in row["sources"]:
                assert glance.number(source["format"], value_at(source)).removesuffix(" %") in figures, (row["key"], source)


def recomputed() -> dict[str, tuple[str, dict]]:
    """Each row's word and per-n_EC test words, from the verdicts recomputed on the committed per-run
    results (and the pull stage's verdicts), by reports/words.py."""
    params = load_params(ROOT / "params.yaml")
    alpha, margin = params.verdicts.alpha, params.verdicts.margin_ratio
    runs = sim.collect(ROOT / "results/train_sim", params.train_sim.variants, params.train_sim.seeds)
    split = params.train_real.splits[0]
    summary = real.summarize(real.collect(ROOT / "results/train_real", split, params.train_real.models,
                                          params.train_real.n_ec, params.train_real.seeds_of(split)), alpha, margin)
    families = summary["families"]

    def test_words(verdicts, keep=lambda n: True):
        return {n: w.test_word(x) for n, x in verdicts.items() if keep(n)}

    def paper(verdicts, claim, keep=lambda n: True):
        return w.claim_summary(test_words(verdicts, keep), claim)[0], test_words(verdicts, keep)

    def beyond(verdicts, keep=lambda n: True):
        return w.clauses(test_words(verdicts, keep)), test_words(verdicts, keep)

    headline = json.loads((REPORTS / "pull_headline.json").read_text(encoding="utf-8"))
    real_key = max(headline["real"], key=lambda name: headline["real"][name]["n_ec"])
    transfer = sim_to_real.summarize(json.loads((ROOT / "results/sim_to_real.json").read_text(encoding="utf-8")),
                                     real.collect(ROOT / "results/train_real", "stitch", params.train_real.models,
                                                  params.train_real.n_ec, params.train_real.seeds_of("stitch")),
                                     alpha, margin)["families"]
    sim_rate, real_rate = (glance.rate_from_json(r["rate"]) for r in (headline["sim"], headline["real"][real_key]))
    textile = {side: (glance.rate_from_json(r["textile"]["rate"]), glance.efficiency_from_json(r["textile"]["efficiency"]))
               for side, r in (("sim", headline["sim"]), ("real", headline["real"][real_key]))}
    return {
        "table1_force": (w.single_claim_word(w.test_word(sim.compare(runs, "ec1", "baseline", alpha, margin)), w.LOWER), {}),
        "table1_oracle": (w.single_claim_word(w.test_word(sim.compare(runs, "ec1", "oracle", alpha, margin)), w.ALIKE), {}),
        "table1_graph": (w.single_claim_word(w.test_word(sim.compare(runs, "ec1", "baseline", alpha, margin, "graph_mse")),
                                             w.ALIKE), {}),
        "fig6b_no_ec": paper(families["mlp/vs_nec1"]["verdicts"], w.HIGHER, lambda n: n == 0),
        "fig6b_mlp": paper(families["mlp/vs_nec1"]["verdicts"], w.LOWER, lambda n: n >= 2),
        "fig6b_ec_curve": beyond(families["ec_curve/vs_nec1"]["verdicts"], lambda n: n >= 2),
        "ec_curve_vs_cubic": beyond(families["ec_curve/within_vs_pchip_reference"]["verdicts"]),
        "pull_sim_rate": (w.rate_phrase(sim_rate), {}),
        "pull_real_rate": (w.rate_phrase(real_rate), {}),
        **{f"pull_{side}_textile_rate": (w.rate_phrase(rate), {}) for side, (rate, _e) in textile.items()},
        **{f"pull_{side}_textile_efficiency": (f"{w.efficiency_word(e)} {100 * e.bar:g} %", {})
           for side, (_r, e) in textile.items()},
        **{f"sim_to_real_{model}": beyond(transfer[f"{model}/sim_vs_real_trained"]["verdicts"])
           for model in ("mlp", "ec_curve")},
        "sim_to_real_best": beyond(transfer["sim_trained/ec_curve_vs_mlp"]["verdicts"]),
        **{f"{study}:{name}": beyond(verdicts) for study, name, verdicts in study_verdicts()},
    }


def study_verdicts():
    """(study, family, {n_ec: verdict}) of every study the glance shows, recomputed from its records.json
    by the study's own tests."""
    for file in report_stage.FINDINGS:
        study = Path(file).parent.name
        module = importlib.import_module(f"studies.{study}.__main__")
        families = module.families(json.loads((ROOT / file).with_name("records.json").read_text(encoding="utf-8")))
        for name in json.loads((ROOT / file).read_text(encoding="utf-8"))["shown"]:
            yield study, name, families[name]["verdicts"]


def test_every_word_of_the_glance_is_what_reports_words_gives_its_recomputed_verdicts():
    expected = recomputed()
    assert {r["key"]: r["word"] for r in ROWS} == {key: word for key, (word, _cells) in expected.items()}
    for row in ROWS:
        assert {int(n): cell["word"] for n, cell in row["cells"].items()} == expected[row["key"]][1], row["key"]


def test_every_summary_word_follows_the_stated_rule_from_its_per_n_ec_words():
    for row in ROWS:
        cells = {int(n): cell["word"] for n, cell in row["cells"].items()}
        if not cells:
            continue
        if row["table"] == glance.PAPER:
            assert (row["word"], row["because"]) == w.claim_summary(cells, row["claim_direction"]), row["key"]
            stances = {w.stance(word, row["claim_direction"]) for word in cells.values()}
            if w.CONFIRMS in stances and w.OPPOSES not in stances:  # never a bare negative
                assert row["word"] in (w.REPRODUCED, w.PARTLY), row["key"]
        else:
            assert row["word"] == w.clauses(cells), row["key"]


def test_the_rule_itself_reads_no_family_backwards():
    """The rule the table states, on one all-confirm, one mixed, one opposed and one too-few family,
    and a guard that fails a row with some confirmations, no opposition and a negative word."""
    families = {"all": {2: w.BETTER, 3: w.BETTER}, "mixed": {2: w.BETTER, 3: w.NO_DIFFERENCE},
                "opposed": {2: w.BETTER, 3: w.WORSE}, "few": {2: w.TOO_FEW, 3: w.TOO_FEW}}
    assert {name: w.claim_summary(cells, w.LOWER)[0] for name, cells in families.items()} == {
        "all": w.REPRODUCED, "mixed": w.PARTLY, "opposed": w.CONTRADICTED, "few": w.UNDECIDED}

    def reads_backwards(word: str, cells: dict) -> bool:
        stances = {w.stance(x, w.LOWER) for x in cells.values()}
        return w.CONFIRMS in stances and w.OPPOSES not in stances and word in (w.NOT_REPRODUCED, w.UNDECIDED)

    assert reads_backwards(w.NOT_REPRODUCED, families["mixed"])  # the row this issue found: now caught
    assert not any(reads_backwards(w.claim_summary(cells, w.LOWER)[0], cells) for cells in families.values())


def test_each_result_has_one_word_in_the_readme_the_page_and_the_report_that_states_it():
    html = plain((REPORTS / "index.html").read_text(encoding="utf-8"))
    readme = readme_block()
    for row in ROWS:
        word = f"**{row['word']}**"
        assert word in readme and row["word"] in html, row["key"]
        report = (REPORTS / row["link"]).read_text(encoding="utf-8")
        for phrase in row["phrases"]:
            if phrase.startswith("| "):  # its comparison's line in the report's table: the same test word
                lines = [line for line in report.splitlines() if line.startswith(phrase)]  # the first split's first
                assert lines, (row["key"], phrase)
                shown = lines[0].strip().strip("|").split(" | ")[-1].strip()
                n_ec = phrase.split(" | ")[-1].strip(" |")
                expected = row["cells"][n_ec]["word"] if row["cells"] else row["because"].split(": ")[-1]
                assert shown == expected, (row["key"], phrase)
            else:
                assert phrase in report, (row["key"], phrase)
    # the reports say "undecided" only where it is a claim's word or a sentence's reason, never for a
    # comparison the glance calls "no difference shown"
    for name in ("real_nec.md", "sim_to_real.md", "table1.md"):
        for line in (REPORTS / name).read_text(encoding="utf-8").splitlines():
            if line.startswith("| ") and "textiles" not in line:
                assert not line.rstrip().endswith("| undecided |"), (name, line)
    brief = (REPORTS / "real_nec.md").read_text(encoding="utf-8")
    fig6b = next(r for r in ROWS if r["key"] == "fig6b_mlp")
    assert f"{fig6b['word']} on" in brief and fig6b["because"] in brief


def test_a_rate_row_names_its_guarantee_counts_its_units_names_its_worst_textile_and_resamples_textiles():
    headline = json.loads((REPORTS / "pull_headline.json").read_text(encoding="utf-8"))
    rates = [r for r in ROWS if r["key"].endswith("_rate")]
    assert {r["key"] for r in rates} == {"pull_sim_rate", "pull_sim_textile_rate", "pull_real_rate", "pull_real_textile_rate"}
    for row in rates:
        record = headline["sim"] if row["key"].startswith("pull_sim") else headline["real"][max(
            headline["real"], key=lambda k: headline["real"][k]["n_ec"])]
        by_textile = "_textile_" in row["key"]
        rate = glance.rate_from_json(record["textile"]["rate"] if by_textile else record["rate"])
        share = glance.number('%', rate.violations / rate.plans)
        assert row["ours"] == (f"{rate.violations} of {rate.plans} test textiles ({share}), {rate.textiles} distinct; the "
                               f"worst textile holds {rate.worst_textile[1] if rate.worst_textile else 0}" if by_textile else
                               f"{rate.violations} of {rate.plans} plans ({share}) on {rate.textiles} textiles; the "
                               f"worst textile holds {rate.worst_textile[1]}")
        low, high = glance.textile_interval(rate)  # the textile bootstrap's two one-sided 95 % bounds
        assert row["interval"] == f"{glance.number('%', low)}–{glance.number('%', high)} (90 %)"
        assert row["because"] == w.rate_reason(rate) and len(row["because"].split()) <= 3
        assert ("a guarantee of textiles" if by_textile else "a guarantee of plans") in row["claim"]


def test_the_caveats_hold_at_most_five_lines_with_their_numbers_and_the_glossary_one():
    text = (REPORTS / "glance.md").read_text(encoding="utf-8")
    caveats = [line for line in text.splitlines() if line.startswith("> - ")]
    assert 1 <= len(caveats) <= 5
    table1 = json.loads((REPORTS / "table1.json").read_text(encoding="utf-8"))
    assert f"{table1['baseline_over_ec1_rms']['ratio']:.2f}×" in caveats[0]
    assert any("p = 0.125" in line for line in caveats)  # the stretch split's 4 textiles
    assert any("90 % simulated, 85 % real" in line for line in caveats)
    assert any("seeds 0–3 are the 4 folds of one cross-validation" in line for line in caveats)
    assert len([line for line in text.splitlines() if line.startswith("*Glossary.*")]) == 1


def test_the_terminal_glance_is_the_runs_claims_and_words_in_a_screen():
    done = subprocess.run([sys.executable, "-m", "elastic_context", "glance", "--reports", str(REPORTS)],
                          capture_output=True, text=True, check=True)
    assert done.stdout == glance.terminal(GLANCE)
    lines = done.stdout.splitlines()
    assert len(lines) <= 30 and all(plain(row["claim"]) in done.stdout for row in ROWS)
    assert all(f"{plain(row['claim'])}: {row['word']}" in done.stdout for row in ROWS)
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    recipe = makefile[makefile.index("\nrepro:"):].split("\n\n")[0].splitlines()
    assert recipe[-1].strip() == "@$(BIN)/elastic-context glance"  # the last thing `make repro` prints
    missing = subprocess.run([sys.executable, "-m", "elastic_context", "glance", "--reports", "/nonexistent"],
                             capture_output=True, text=True)
    assert missing.returncode == 2 and missing.stdout == "" and len(missing.stderr.splitlines()) == 1
    assert "/nonexistent/glance.json" in missing.stderr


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


def test_a_chromium_screenshot_of_the_page_shows_both_tables_above_the_first_figure(tmp_path):
    async def look():
        browser = Browser(tmp_path / "profile")
        try:
            await browser.connect()
            await browser.open((REPORTS / "index.html").as_uri())
            await browser.wait_for_text("results at a glance")
            boxes = await browser.evaluate(
                "(() => { const t = [...document.querySelectorAll('table')].slice(0, 2).map(e => e.getBoundingClientRect());"
                " const f = document.querySelector('img').getBoundingClientRect();"
                " return {top: t[0].top, bottom: t[1].bottom, figureTop: f.top,"
                " rows: [...document.querySelectorAll('table')].slice(0, 2).map(e => e.rows.length)}; })()")
            shot = await browser.call("Page.captureScreenshot", session=True, format="png")
            return boxes, base64.b64decode(shot["data"])
        finally:
            await browser.close()

    boxes, png = asyncio.run(look())
    (tmp_path / "index.png").write_bytes(png)
    assert png.startswith(b"\x89PNG") and len(png) > 10_000
    assert boxes["rows"] == [sum(r["table"] == kind for r in ROWS) + 1 for kind in (glance.PAPER, glance.BEYOND)]
    assert 0 <= boxes["top"] < 1200  # the first table on the first screen of a 1600 × 1200 window
    assert boxes["bottom"] <= boxes["figureTop"]


def test_a_studys_findings_become_rows_beyond_the_paper_with_their_runs_provenance(tmp_path):
    """studies/findings.py's record of a hand-made family over 10 textiles (the first half the second's
    error at n_EC 2, the same but for ±1 % at 5) as the report stage turns it into a glance row."""
    from studies import findings

    second = {f"t{i}": 1.0 + i for i in range(10)}
    first = {t: v / 2 for t, v in second.items()}
    near = {t: v * (1.01 if i % 2 else 0.99) for i, (t, v) in enumerate(second.items())}
    families = {"a/b": findings.family({2: (first, second), 5: (near, second)}, "A finding", "a vs b", 0.05, 1.25, w.LOWER)}
    runs = {"x": {"profile": "p", "commit": "abc1234", "cpu": "CPU (AVX2)", "date": "2026-12-24"},
            "y": {"profile": "default", "commit": "abc1234", "cpu": "CPU (AVX2)", "date": "2026-12-24"}}
    findings.write(tmp_path / "findings.json", families, ["a/b"], runs, "studies/s/s.md")
    with pytest.raises(KeyError, match="not computed"):
        findings.write(tmp_path / "other.json", families, ["c/d"], runs, "studies/s/s.md")
    assert not (tmp_path / "other.json").exists()
    [row] = glance.findings_rows(json.loads((tmp_path / "findings.json").read_text()), "studies/s/findings.json")
    assert row.claim == "A finding (profiles `p` and `default`, commit `abc1234`, CPU (AVX2), 2026-12-24)"
    assert row.table == glance.BEYOND and row.textiles == 10 and row.link == "../studies/s/s.md"
    assert {n: c["word"] for n, c in row.cells.items()} == {2: w.BETTER, 5: w.EQUIVALENT}
    assert row.cells[2]["ratio"] == pytest.approx(0.5) and row.cells[5]["ratio"] == pytest.approx(1.0, abs=1e-3)
    assert row.word == "better at 2; equivalent at 5" and row.comparison == "a vs b"
    assert row.sources[0] == {"file": "studies/s/findings.json", "path": ["families", "a/b", "intervals", "2", "0"],
                              "format": ".2f"}
    lines = findings.table_lines(families, ["a/b"])
    assert [line.split(" | ")[-1] for line in lines[2:]] == ["better |", "equivalent |"]
    assert all(line.startswith(phrase) for line, phrase in zip(lines[2:], row.phrases))
