"""The MLflow UI as a user meets it: `mlflow ui` on 127.0.0.1 over a store that the train_sim stage
filled, an experiment's page from `elastic-context ui-urls` rendered by headless Chromium (Debian's
`chromium`; .ci/run installs it), and assertions on the rendered DOM."""

from __future__ import annotations

import asyncio
import html
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from browser import Browser
from elastic_context.cli import main as cli_main
from elastic_context.stages import log_models
from elastic_context.stages import train_real as real_stage
from elastic_context.stages import train_sim as stage
from servers import free_port, start, stop, wait_until_healthy, without_job_runners
from stores import begin_store
from test_train_real import write_tiny_project
from test_train_sim import write_fake_episodes

MLFLOW = Path(sys.executable).parent / "mlflow"

pytestmark = pytest.mark.slow


def rendered_text(url: str, profile: Path) -> str:
    browser = shutil.which("chromium")
    assert browser, "the UI test needs Debian's chromium: apt-get install chromium (.ci/run does)"
    completed = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1600,1200",
         f"--user-data-dir={profile}", "--virtual-time-budget=40000", "--dump-dom", url],
        capture_output=True, text=True, timeout=180)
    assert completed.returncode == 0, completed.stderr[-2000:]
    body = re.sub(r"<script.*?</script>|<style.*?</style>", "", completed.stdout, flags=re.S)
    return html.unescape(re.sub(r"<[^>]+>", "\n", body))


@pytest.fixture(scope="module")
def mlflow_ui(tmp_path_factory, empty_store_template):
    """`mlflow ui` on 127.0.0.1 over a store the train_sim stage filled (baseline and ec1, seed 0), with
    one train_real run (stitch mlp n_EC 1, seed 0), their logged models, and the sim ec1 model
    promoted to `champion`."""
    root = tmp_path_factory.mktemp("mlflow-ui")
    episodes = write_fake_episodes(root / "episodes")
    write_tiny_project(root)
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["train_real"].update(splits=["stitch"], models=["mlp"], n_ec=[1], seeds=[0], stretch_seeds=[0])
    params["train_sim"] = {"epochs": 2, "batch_size": 16, "folds": 3, "val_textiles": 1, "variants": ["baseline", "ec1"],
                           "seeds": [0]}
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    store = begin_store(empty_store_template, root)
    sim = root / "sim"
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MLFLOW_TRACKING_URI", store)
        patch.chdir(root)
        stage.run(root / "params.yaml", episodes, stage.Layout(sim / "metrics", sim / "models", sim / "results",
                                                               sim / "forecasts", sim / "runs"))
        real_stage.run(root / "params.yaml", root / "dataset.h5", real_stage.Layout(
            root / "metrics", root / "models", root / "results", root / "runs"))
        assert log_models.main(["--out-dir", "logged", "--real-records", "runs", "--real-models", "models",
                                "--real-results", "results", "--real-data", "dataset.h5", "--sim-records", "sim/runs",
                                "--sim-models", "sim/models", "--sim-results", "sim/results",
                                "--sim-data", str(episodes)]) == 0
        assert cli_main(["promote", "sim", "ec1"]) == 0
    port = free_port()
    log = root / "mlflow-ui.log"
    process = start([str(MLFLOW), "ui", "--backend-store-uri", store, "--host", "127.0.0.1", "--port", str(port),
                     "--workers", "1"], log, env=without_job_runners())
    base = f"http://127.0.0.1:{port}"
    wait_until_healthy(f"{base}/health", process, log)
    yield base, store
    stop(process)


def test_an_experiment_opens_on_its_training_runs_and_metric_charts(mlflow_ui, tmp_path, capsys):
    base, store = mlflow_ui
    assert cli_main(["ui-urls", "--base-url", base, "--store", store]) == 0
    urls = dict(line.split(": ", 1) for line in capsys.readouterr().out.splitlines())
    assert set(urls) == {"sim-force-forecasting", "real-force-forecasting"}
    text = rendered_text(urls["sim-force-forecasting"], tmp_path / "chromium")
    assert "sim-force-forecasting" in text
    assert "Send your first trace" not in text  # not the GenAI onboarding page
    assert "baseline-seed0" in text and "ec1-seed0" in text  # every run is listed
    assert "test/force_mse_mean" in text  # a chart of the metric Table I is made of


def test_from_the_front_page_one_click_on_model_training_opens_experiments_on_their_runs(mlflow_ui, tmp_path):
    """The README's plain path: the front page, then an experiment. MLflow 3.18 opens it on GenAI's
    trace onboarding until the sidebar's workflow switch says Model training; the browser keeps that."""
    base, _ = mlflow_ui
    profile = tmp_path / "chromium-profile"

    async def front_page_then_experiment(browser: Browser, switch: bool, expect_runs: bool) -> tuple[str, str]:
        await browser.open(f"{base}/")
        await browser.wait_for_text("sim-force-forecasting")
        if switch:
            await browser.click("Model training", selector="[role=button]")
        await browser.click("sim-force-forecasting", selector="a")
        text = await browser.wait_for_text("ec1-seed0" if expect_runs else "Send your first trace")
        return text, await browser.location()

    async def scenario() -> list[tuple[str, str]]:
        visits = []
        # as shipped; the click; the browser quit and reopened, no click
        for switch, expect_runs in ((False, False), (True, True), (False, True)):
            browser = Browser(profile)
            try:
                await browser.connect()
                visits.append(await front_page_then_experiment(browser, switch, expect_runs))
            finally:
                await browser.close()
        return visits

    (shipped, _), (clicked, clicked_at), (later, later_at) = asyncio.run(scenario())
    assert "ec1-seed0" not in shipped  # MLflow's own default: the GenAI onboarding, no runs
    for text, location in ((clicked, clicked_at), (later, later_at)):
        assert "/experiments/" in location and "/runs" in location and "workflowType=machine_learning" in location
        assert "Send your first trace" not in text
        assert "baseline-seed0" in text and "ec1-seed0" in text  # the runs table


def test_the_models_tabs_list_the_logged_models_and_the_registered_model_shows_its_alias(mlflow_ui, tmp_path):
    """What a team member picks from: each experiment's Models tab lists its runs' logged models, and the
    registered model's page shows the version `promote` pointed `champion` at."""
    from mlflow.tracking import MlflowClient

    base, store = mlflow_ui
    client = MlflowClient(tracking_uri=store)
    for experiment, models in (("sim-force-forecasting", ("baseline-seed0", "ec1-seed0")),
                               ("real-force-forecasting", ("stitch-mlp-nec1-seed0",))):
        experiment_id = client.get_experiment_by_name(experiment).experiment_id
        text = rendered_text(f"{base}/#/experiments/{experiment_id}/models", tmp_path / f"profile-{experiment_id}")
        assert all(name in text for name in models), text[-1500:]
    version = client.get_model_version_by_alias("elastic-context-sim-ec1", "champion").version
    text = rendered_text(f"{base}/#/models/elastic-context-sim-ec1", tmp_path / "profile-registry")
    assert "champion" in text and f"Version {version}" in text, text[-1500:]
