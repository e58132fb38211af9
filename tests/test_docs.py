"""README is the front door: one screen of what to type and where to look, links that resolve, and
no result numbers that the next run would make stale (they live in reports/ and docs/)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
DOCS = sorted((ROOT / "docs").glob("*.md"))
STUDIES = sorted((ROOT / "studies").rglob("*.md"))
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def test_readme_fits_in_150_lines_and_its_first_screen_says_what_to_type_and_where_to_look():
    lines = README.splitlines()
    assert len(lines) <= 150
    first_screen = "\n".join(lines[:40])
    for needed in ("make repro", "make test", "reports/index.html", "make ui", "http://127.0.0.1:5000"):
        assert needed in first_screen, needed


def test_readme_states_no_number_a_run_produces():
    """Result-like numbers (an MSE, a ratio, a p-value, a measured duration) belong to reports/ and docs/,
    except in the results at a glance, which the report stage writes (tests/test_glance.py holds it to
    the reports' JSON)."""
    from elastic_context.reports import glance

    result_like = re.compile(r"\d+\.\d+ ?(×|N²|N\^2|m²|s\b|min\b|%)|\d+(\.\d+)?× |p = \d|\d+(\.\d+)? ?(s|min) (on|for)")
    start, end = README.index(glance.BEGIN), README.index(glance.END)
    text = README[:start] + README[end:]
    assert [m.group(0) for m in result_like.finditer(text)] == []


@pytest.mark.parametrize("document", [ROOT / "README.md", *DOCS, *STUDIES], ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(document):
    text = document.read_text(encoding="utf-8")
    targets = [t for t in LINK.findall(text) if not t.startswith(("http://", "https://", "mailto:"))]
    missing = [t for t in targets if not (document.parent / t).exists()]
    assert missing == [], f"{document.name}: links to missing files {missing}"


def test_the_moved_guides_exist_and_readme_links_each():
    for guide in ("results", "experiments", "cluster", "development", "architecture", "data", "reliability",
                  "statistics"):
        assert (ROOT / "docs" / f"{guide}.md").is_file()
        assert f"](docs/{guide}.md)" in README, guide
    for page in ("benchmarks/README.md", "studies/README.md"):
        assert f"]({page})" in README, page


def test_docs_holds_only_guides_and_benchmarks_only_timing_scripts():
    assert sorted(p.suffix for p in (ROOT / "docs").iterdir()) == [".md"] * len(list((ROOT / "docs").iterdir()))
    scripts = {p.name for p in (ROOT / "benchmarks").glob("*.py")}
    assert scripts == {"cluster_scaling.py", "cluster_training.py", "epoch_loop.py", "gnn_throughput.py", "install.py", "kernel_build.py",
                       "live_logging.py",
                       "pipeline_breakdown.py", "pool_start.py", "real_calibration_cost.py", "sim_throughput.py", "stage_gc.py",
                       "team_server_load.py"}


def test_every_study_is_a_folder_with_its_readme_script_and_an_index_line():
    index = (ROOT / "studies" / "README.md").read_text(encoding="utf-8")
    for folder in sorted(p for p in (ROOT / "studies").iterdir() if p.is_dir() and not p.name.startswith("__")):
        assert (folder / "README.md").is_file() and (folder / "__init__.py").is_file(), folder.name
        assert f"]({folder.name}/README.md)" in index, folder.name
        readme = (folder / "README.md").read_text(encoding="utf-8")
        assert "**Question.**" in readme and "**Rerun.**" in readme, folder.name


def test_the_declared_variable_files_are_listed_in_the_docs_ignored_by_git_and_no_dvc_output():
    """What may differ between two runs of the same inputs (tools/compare_outputs.py) is named in
    docs/reliability.md, kept out of git, and kept out of dvc.lock (no stage declares it)."""
    import subprocess
    import sys

    sys.path.insert(0, str(ROOT / "tools"))
    import compare_outputs

    section = (ROOT / "docs" / "reliability.md").read_text(encoding="utf-8").split("## Same inputs, same bytes")[1]
    listed = re.findall(r"^- `([^`]+)`", section, flags=re.M)
    assert list(compare_outputs.VARIABLE) == listed[:len(compare_outputs.VARIABLE)]
    dvc_yaml = (ROOT / "dvc.yaml").read_text(encoding="utf-8")
    for name in compare_outputs.VARIABLE:
        assert subprocess.run(["git", "check-ignore", "-q", name], cwd=ROOT).returncode == 0, name
        assert name not in dvc_yaml
