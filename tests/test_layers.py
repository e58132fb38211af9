"""The package's layers point one way (docs/architecture.md): no module imports from a layer above
its own, and nothing that reads data or trains imports the simulator."""

from pathlib import Path

import pytest

from test_dvc_pipeline import PACKAGE, closure, project_imports

# top to bottom; a module may import its own layer and those below it
LAYERS = (
    ("entry points", {"stages", "cli", "__main__"}),
    ("reports (formatting only)", {"reports"}),
    ("evaluation (pulls, planning and scoring on models)", {"evaluation"}),
    ("registry (trained runs as MLflow models: logged, summarised, promoted)", {"registry"}),
    ("training and plots", {"training", "plots"}),
    ("data and simulation", {"data", "sim"}),
    ("models and foundations", {"models", "ec", "planning", "io", "config", "errors",
                                "stats", "tracking", "cluster", "team"}),
)
SIMULATOR = {"elastic_context/sim/scene.py", "elastic_context/sim/episode.py"}


def layer(module: str) -> int:
    part = module.split(".")[1] if "." in module else module
    return next(index for index, (_name, members) in enumerate(LAYERS) if part in members)


def modules() -> list[str]:
    names = []
    for path in sorted((PACKAGE / "elastic_context").rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def test_every_module_has_a_layer():
    assert all(isinstance(layer(name), int) for name in modules() if name != "elastic_context")


@pytest.mark.parametrize("module", [m for m in modules() if m != "elastic_context"])
def test_no_module_imports_from_a_layer_above_its_own(module):
    path = PACKAGE / Path(*module.split("."))
    path = path.with_suffix(".py") if path.with_suffix(".py").is_file() else path / "__init__.py"
    imported = project_imports(path) - {"elastic_context"}  # `from elastic_context import ec` names ec too
    above = sorted(name for name in imported if layer(name) < layer(module))
    assert above == [], f"{module} ({LAYERS[layer(module)][0]}) imports from a layer above its own"


@pytest.mark.parametrize("module", ["elastic_context.data.sim_graphs", "elastic_context.data.real_dataset",
                                    "elastic_context.training.sim", "elastic_context.training.real"])
def test_reading_data_and_training_never_import_the_simulator_or_the_raw_cleaning_rules(module):
    reached = {str(p.relative_to(PACKAGE)) for p in closure(module)}
    assert reached & (SIMULATOR | {"elastic_context/data/real.py"}) == set()


def test_the_reports_load_no_model_and_the_training_reads_no_report():
    """Formatting stays formatting: no report module reaches torch or a model file, and editing one
    cannot make a training stage stale (tests/test_pipeline.py checks the last with DVC itself)."""
    from test_dvc_pipeline import closure

    for module in [m for m in modules() if m.startswith("elastic_context.reports.")]:
        reached = {str(p.relative_to(PACKAGE)) for p in closure(module)}
        assert not {p for p in reached if p.startswith(("elastic_context/models/", "elastic_context/training/sim.py",
                                                        "elastic_context/training/real.py"))}, module
    for module in ("elastic_context.stages.train_sim", "elastic_context.stages.train_real"):
        assert not [p for p in closure(module) if "/reports/" in str(p)], module
