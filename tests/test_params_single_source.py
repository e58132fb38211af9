"""One source of truth: every numeric setting that reaches a stage output is a params.yaml key.

Walks every module of the package (its source, with `ast`) and fails on a numeric module-level
constant or a numeric dataclass default that is not in EXCEPTIONS, where each one that stays in
code is named with the reason it is not a setting of the experiment.
"""

import ast
from pathlib import Path

import yaml

from elastic_context.config import Params

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "elastic_context"

EXCEPTIONS = {
    "cli/__init__.EXIT_USAGE": "an exit code",
    "evaluation/saved_models.MOST": "the share of a recording beyond the range that makes the CLI warn: a message, no stage output",
    "stages/entry.EXIT_STAGE_ERROR": "an exit code",
    "cluster/compute.CONNECT_TIMEOUT_S": "how long to wait for a Dask scheduler: no result depends on it",
    "cluster/certificates.VALID_DAYS": "how long the cluster's certificates are valid: security set-up, no result depends on it",
    "team/mlflow_server.AUTH_CACHE_TTL_S": "how long the team server trusts a checked password: security set-up, no result depends on it",
    "team/mlflow_server.AUTH_CACHE_SIZE": "the team server's credential-cache size: security set-up, no result depends on it",
    "team/mlflow_server.SHUTDOWN_GRACE_S": "how long a stopping team server waits for open connections: no result depends on it",
    "sim/scene.GRAVITY": "a physical constant, not a choice",
    "sim/records.TextileSpec.crimp": "0 is what a flat cloth is; a textile's crimp comes from simulate.crimp_max",
    "sim/records.Episode.crimp": "0 is what a flat cloth is; a textile's crimp comes from simulate.crimp_max",
    "models/fused.MAX_HIDDEN": "the compiled kernels' tile limit; wider models run the same algebra eagerly",
    "models/graph_inputs.NODE_INPUT": "the width of the node features the episode format defines",
    "data/real_dataset.SCHEMA_VERSION": "a file-format version",
    "training/records.MM2_PER_M2": "a unit conversion",
    "stats/comparisons.BOOTSTRAP_RESAMPLES": "the stated convention of every interval (stats/comparisons.py), not an experiment setting",
    "stats/comparisons.BOOTSTRAP_SEED": "the stated convention of every interval (stats/comparisons.py), not an experiment setting",
    "reports/sim.UNITS_RESAMPLES": "the stated resampling of the units-reading bootstrap, like stats/comparisons.py's",
    "stats/verdicts.BOOTSTRAP_SEED": "the stated convention of every textile bootstrap (stats/verdicts.py), not an experiment setting",
}


def _is_number(node: ast.AST | None) -> bool:
    if isinstance(node, ast.Constant):
        return isinstance(node.value, (int, float)) and not isinstance(node.value, bool)
    if isinstance(node, ast.UnaryOp):
        return _is_number(node.operand)
    if isinstance(node, ast.BinOp):
        return _is_number(node.left) and _is_number(node.right)
    return False


def _is_dataclass(node: ast.ClassDef) -> bool:
    names = [d.func if isinstance(d, ast.Call) else d for d in node.decorator_list]
    return any((isinstance(n, ast.Name) and n.id == "dataclass") or (isinstance(n, ast.Attribute) and n.attr == "dataclass")
               for n in names)


def numeric_settings_in_code() -> dict[str, int]:
    """'module.NAME' (or 'module.Class.field') → line, for every numeric constant and dataclass default."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        module = path.relative_to(PACKAGE).with_suffix("").as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, (ast.Assign, ast.AnnAssign)) and _is_number(node.value):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                found.update({f"{module}.{t.id}": node.lineno for t in targets if isinstance(t, ast.Name)})
            if isinstance(node, ast.ClassDef) and _is_dataclass(node):
                for item in node.body:
                    if isinstance(item, ast.AnnAssign) and _is_number(item.value):
                        found[f"{module}.{node.name}.{item.target.id}"] = item.lineno
    return found


def test_no_numeric_setting_hides_in_code_outside_params():
    unexplained = sorted(set(numeric_settings_in_code()) - set(EXCEPTIONS))
    assert unexplained == [], f"numeric constants outside params.yaml (make them params or name why not): {unexplained}"
    stale = sorted(set(EXCEPTIONS) - set(numeric_settings_in_code()))
    assert stale == [], f"exceptions naming constants that no longer exist: {stale}"


def test_the_walk_finds_what_it_looks_for(tmp_path, monkeypatch):
    (tmp_path / "demo.py").write_text("from dataclasses import dataclass\nLIMIT = 2 * 3.0\nNAME = 'x'\n"
                                      "@dataclass\nclass Box:\n    width: float = 0.5\n    label: str = 'a'\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", tmp_path)
    assert set(numeric_settings_in_code()) == {"demo.LIMIT", "demo.Box.width"}


def test_the_simulation_and_cleaning_settings_are_params_with_their_defaults():
    params = yaml.safe_load((PACKAGE.parents[1] / "params.yaml").read_text())
    defaults = Params()
    for section, keys in {"simulate": ("n_vertices", "side_m", "kp", "sphere_radius_m", "n_coarse", "smooth_window",
                                       "max_force", "area_m2"),
                          "real": ("tracking_glitch_mm", "max_length_jump_fraction", "max_force_jump_fraction",
                                   "collapse_min_drop_n", "max_after_peak_fraction"),
                          "train_real": ("threads",)}.items():
        for key in keys:
            assert params[section][key] == getattr(getattr(defaults, section), key), f"{section}.{key}"


def test_the_default_episode_config_hash_is_the_one_of_the_committed_episodes():
    """Moving the scene and episode defaults into params.yaml must not re-simulate anything: the
    default profile's episodes (dvc.lock's data/sim/episodes) carry this config hash."""
    from elastic_context.config import load_params
    from elastic_context.sim.dataset import config_hash, episode_config

    params = load_params(PACKAGE.parents[1] / "params.yaml")
    assert config_hash(episode_config(params.simulate)) == "ea4235d20f4ed3c7"
    moved = params.simulate.model_copy(update={"sphere_radius_m": 0.06})
    assert config_hash(episode_config(moved)) != "ea4235d20f4ed3c7"  # and a changed value does change it
