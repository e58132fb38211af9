"""The MLflow UI as a user meets it: `mlflow ui` on 127.0.0.1 over a store that the train_sim stage
filled, an experiment's page from `elastic-context ui-urls` rendered by headless Chromium (Debian's
`chromium`; .ci/run installs it), and assertions on the rendered DOM."""

from __future__ import annotations

import html
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import yaml

from elastic_context.cli import main as cli_main
from elastic_context.stages import train_sim as stage
from test_train_sim import episodes  # noqa: F401  (the fixture)

MLFLOW = Path(sys.executable).parent / "mlflow"

pytestmark = pytest.mark.slow


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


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


@pytest.fixture()
def mlflow_ui(tmp_path, episodes, monkeypatch):  # noqa: F811
    (tmp_path / "params.yaml").write_text(yaml.safe_dump({"train_sim": {"epochs": 2, "batch_size": 16, "folds": 3,
                                                                         "val_textiles": 1}}))
    store = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", store)
    monkeypatch.chdir(tmp_path)
    for variant in ("baseline", "ec1"):
        stage.run(tmp_path / "params.yaml", variant, 0, episodes, tmp_path / "metrics", tmp_path / "models",
                  tmp_path / "results")
    port = free_port()
    log = open(tmp_path / "mlflow-ui.log", "w")
    process = subprocess.Popen([str(MLFLOW), "ui", "--backend-store-uri", store, "--host", "127.0.0.1",
                                "--port", str(port), "--workers", "1"],
                               stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while True:
        try:
            with urllib.request.urlopen(f"{base}/health", timeout=2) as response:
                if response.status == 200:
                    break
        except OSError:
            pass
        assert process.poll() is None, (tmp_path / "mlflow-ui.log").read_text()[-3000:]
        assert time.monotonic() < deadline, "mlflow ui did not come up"
        time.sleep(0.5)
    yield base, store
    os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def test_an_experiment_opens_on_its_training_runs_and_metric_charts(mlflow_ui, tmp_path, capsys):
    base, store = mlflow_ui
    assert cli_main(["ui-urls", "--base-url", base, "--store", store]) == 0
    urls = dict(line.split(": ", 1) for line in capsys.readouterr().out.splitlines())
    assert set(urls) == {"sim-force-forecasting"}  # the real experiment has no runs in this store
    text = rendered_text(urls["sim-force-forecasting"], tmp_path / "chromium")
    assert "sim-force-forecasting" in text
    assert "Send your first trace" not in text  # not the GenAI onboarding page
    assert "baseline-seed0" in text and "ec1-seed0" in text  # every run is listed
    assert "test/force_mse_mean" in text  # a chart of the metric Table I is made of
