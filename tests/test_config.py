"""params.yaml faults: one line naming the key, the value and what is allowed, before any work."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from elastic_context.cli import main as cli_main
from elastic_context.config import Params, TrainRealConfig, load_params, parse_params, profile_overrides, profile_params
from elastic_context.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
PROFILES = ROOT / "profiles"

BAD_PARAMS = [
    ({"train_real": {"n_ec": [-1]}}, "train_real.n_ec: -1 is not allowed; allowed: integers 0..5"),
    ({"train_real": {"epochs": "many"}}, "train_real.epochs: 'many' is not allowed; allowed: an integer"),
    ({"train_real": {"seeds": []}}, "train_real.seeds: empty list"),
    ({"train_real": {"seeds": [0, 1], "stretch_seeds": [0, 5]}},
     "train_real.stretch_seeds: "),  # … [5] is not allowed; allowed: a subset of train_real.seeds [0, 1]
    ({"train_real": {"stitch_folds": 1}}, "train_real.stitch_folds: 1 is not allowed; allowed: an integer >= 2"),
    ({"verdicts": {"margin_ratio": 0.9}}, "verdicts.margin_ratio: 0.9 is not allowed"),
    ({"train_real": {"models": ["mlp", "gp"]}}, "train_real.models: 'gp' is not allowed; allowed: mlp, ec_curve"),
    ({"simulate": {"workers": 0}}, "simulate.workers: 0 is not allowed; allowed: an integer >= 1"),
    ({"simulate": {"k_start": 50, "k_stop": 20}}, "simulate.k_stop: 20 is not allowed"),
    ({"simulate": {"n_ec": []}}, "simulate.n_ec: empty list"),
    ({"train_sim": {"variants": ["ec3"]}}, "train_sim.variants: 'ec3' is not allowed; allowed: baseline, oracle"),
    ({"train_sim": {"variants": ["teacher"]}}, "train_sim.variants: 'teacher' is not allowed"),
    ({"train_sim": {"seeds": []}}, "train_sim.seeds: empty list"),
    ({"train_sim": {"lr": -1}}, "train_sim.lr: -1.0 is not allowed; allowed: a number > 0"),
    ({"train_sim": {"threads": 0}}, "train_sim.threads: 0 is not allowed"),
    ({"train_sim": {"accelerator": "tpu"}}, "train_sim.accelerator: 'tpu' is not allowed; allowed: cpu, cuda"),
    ({"train_real": {"accelerator": "gpu"}}, "train_real.accelerator: 'gpu' is not allowed; allowed: cpu, cuda"),
    ({"real": {"sigma_maxx": 1.0}}, "real.sigma_maxx: unknown key"),
    ({"realdata": {}}, "realdata: unknown section"),
]


@pytest.mark.parametrize("raw, message", BAD_PARAMS)
def test_bad_values_name_the_key_value_and_what_is_allowed(raw, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(".", r"\.")) as error:
        parse_params(raw)
    assert "\n" not in str(error.value)


def test_empty_params_give_the_documented_defaults():
    assert parse_params({}).train_real == TrainRealConfig()


def test_params_yaml_states_every_key_with_its_one_default():
    """params.yaml is the default profile: every key the models validate, at the models' defaults."""
    stated = yaml.safe_load((ROOT / "params.yaml").read_text())
    assert set(stated) == set(Params.model_fields)
    for section, values in stated.items():
        model = Params.model_fields[section].annotation
        assert set(values) == set(model.model_fields), section
    assert load_params(ROOT / "params.yaml") == Params()


def test_not_yaml_and_missing_files(tmp_path):
    (tmp_path / "params.yaml").write_text("train_real: [unclosed\n")
    with pytest.raises(ConfigError, match="params.yaml: not valid YAML"):
        load_params(tmp_path / "params.yaml")
    with pytest.raises(ConfigError, match="nope.yaml: no such params file"):
        load_params(tmp_path / "nope.yaml")


STAGES = ["simulate", "load_real", "train_real", "train_sim", "pull", "sim_to_real", "report"]
# Every stage's main() in one process, each in its own folder with its stderr (file descriptor 2, so
# that logging and warnings are caught too) in a file: one interpreter start and torch import for all.
RUN_STAGES = """
import importlib, json, os, sys
results = {}
for stage, folder in json.loads(sys.argv[1]).items():
    os.chdir(folder)
    os.environ["MLFLOW_TRACKING_URI"] = f"sqlite:///{folder}/mlflow.db"
    with open(os.path.join(os.path.dirname(folder), stage + ".stderr"), "w") as err:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(err.fileno(), 2)
        try:
            code = importlib.import_module(f"elastic_context.stages.{stage}").main(["--params", "params.yaml"])
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
    results[stage] = code
print(json.dumps(results))
"""


@pytest.fixture(scope="module")
def refused_stages(tmp_path_factory):
    """{stage: (exit code, its stderr, the files in its folder)} of every stage given params with an empty list."""
    root = tmp_path_factory.mktemp("refused")
    folders = {}
    for stage in STAGES:
        (root / stage).mkdir()
        (root / stage / "params.yaml").write_text(yaml.safe_dump({"train_sim": {"seeds": []}}))
        folders[stage] = str(root / stage)
    completed = subprocess.run([sys.executable, "-c", RUN_STAGES, json.dumps(folders)], capture_output=True, text=True,
                               env={"PATH": "", "PYTHONPATH": os.environ.get("PYTHONPATH", "")}, timeout=300)
    assert completed.returncode == 0, completed.stderr[-3000:]
    codes = json.loads(completed.stdout.splitlines()[-1])
    return {stage: (codes[stage], (root / f"{stage}.stderr").read_text(), sorted(p.name for p in (root / stage).iterdir()))
            for stage in STAGES}


@pytest.mark.parametrize("stage", STAGES)
def test_every_stage_refuses_bad_params_with_one_line_before_work(refused_stages, stage):
    code, stderr, files = refused_stages[stage]
    assert code == 1
    errors = [line for line in stderr.splitlines() if "error" in line]
    assert errors == [f"{stage}: error: train_sim.seeds: empty list; allowed: at least one value"]
    assert files == ["params.yaml"]  # nothing written, no store created


def test_profiles_overlay_params_and_unknown_profiles_are_refused(tmp_path):
    assert profile_overrides("default", PROFILES) == {}
    overlay = yaml.safe_load((PROFILES / "paper.yaml").read_text())
    overrides = profile_overrides("paper", PROFILES)
    assert overrides == {f"{section}.{key}": value for section, values in overlay.items() for key, value in values.items()}
    base = yaml.safe_load((ROOT / "params.yaml").read_text())
    merged, params = profile_params("paper", ROOT / "params.yaml", PROFILES)
    for dotted, value in overrides.items():  # the overlay's values replace params.yaml's ...
        section, key = dotted.split(".")
        assert merged[section][key] == value
    for section, values in base.items():  # ... and every other key keeps params.yaml's value
        for key, value in values.items():
            if f"{section}.{key}" not in overrides:
                assert merged[section][key] == value, f"{section}.{key}"
    assert len(params.simulate.k_values()) == 100 and params.train_sim.folds == 5  # the paper: 100 textiles, 80/20
    with pytest.raises(ConfigError, match="profile: 'papr' does not exist; allowed: default, paper, stiffening, tiny"):
        profile_overrides("papr", PROFILES)
    (tmp_path / "broken.yaml").write_text(yaml.safe_dump({"train_sim": {"seeds": []}}))
    with pytest.raises(ConfigError, match="train_sim.seeds: empty list"):
        profile_params("broken", ROOT / "params.yaml", tmp_path)


def test_profile_cli_prints_dvc_set_arguments_and_writes_params(tmp_path, capsys):
    paths = ["--params", str(ROOT / "params.yaml"), "--profiles-dir", str(PROFILES)]
    assert cli_main(["profile", "paper", *paths]) == 0
    assert capsys.readouterr().out.split("\n")[:4] == [
        "-S simulate.k_step=1", "-S simulate.task_speed=0.1", "-S train_sim.variants=[baseline,oracle,ec1,ec2,ec5]",
        "-S train_sim.seeds=[0,1,2]"]
    assert cli_main(["profile", "tiny", *paths, "--write", str(tmp_path / "params.yaml")]) == 0
    assert load_params(tmp_path / "params.yaml") == profile_params("tiny", ROOT / "params.yaml", PROFILES)[1]
    assert cli_main(["profile", "nope", *paths]) == 2
    assert "profile: 'nope' does not exist" in capsys.readouterr().err


def test_check_params_validates_the_dvc_overrides_before_dvc_runs(tmp_path, capsys):
    """`make repro` and `make exp SET=…` call it first: a bad value is one line naming the key, exit 2."""
    from elastic_context.cli import main as cli_main

    (tmp_path / "params.yaml").write_text((ROOT / "params.yaml").read_text())
    params = ["--params", str(tmp_path / "params.yaml")]
    assert cli_main(["check-params", *params, "-S", "train_sim.lr=1e-3", "-S", "train_sim.seeds=[0,1]"]) == 0
    assert cli_main(["check-params", *params, "-S", "train_sim.epochs=x"]) == 2
    assert capsys.readouterr().err == "error: train_sim.epochs: 'x' is not allowed; allowed: an integer\n"
    assert cli_main(["check-params", *params, "-S", "train_sim.epoch=3"]) == 2
    assert capsys.readouterr().err.startswith("error: train_sim.epoch: unknown key")
    assert cli_main(["check-params", *params, "-S", "epochs=3"]) == 2
    assert "'epochs' is not allowed; allowed: section.key" in capsys.readouterr().err
    assert cli_main(["check-params", *params, "--get", "real.source_dir"]) == 0  # what make's recordings step reads
    assert capsys.readouterr().out == "data/raw/stitch-by-stitch\n"
    assert cli_main(["check-params", *params, "-S", "real.source_dir=/elsewhere", "--get", "real.source_dir"]) == 0
    assert capsys.readouterr().out == "/elsewhere\n"
    assert cli_main(["check-params", *params, "--get", "real.nope"]) == 2
    assert "--get real.nope: no such params key" in capsys.readouterr().err
    (tmp_path / "params.yaml").write_text("train_real:\n  lr: [\n")
    assert cli_main(["check-params", *params]) == 2
    assert "params.yaml: not valid YAML" in capsys.readouterr().err
