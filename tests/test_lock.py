"""requirements.lock: every dependency pinned, the environment the tests run in is the locked one, and its install stands
for the team extra's."""

import re
import subprocess
import tomllib
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def locked() -> dict[str, str]:
    lines = [line.strip() for line in (ROOT / "requirements.lock").read_text().splitlines()]
    pins = [line for line in lines if line and not line.startswith("#")]
    assert all(re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*==[^\s=]+", pin) for pin in pins), \
        [pin for pin in pins if "==" not in pin]
    return {canonical(name): version for name, version in (pin.split("==") for pin in pins)}


def test_every_dependency_of_the_package_is_pinned_at_its_installed_version():
    pins = locked()
    for package in ("torch", "pytorch-lightning", "torch-geometric", "pybullet", "mlflow", "dvc", "numpy", "pytest"):
        assert pins[package] == metadata.version(package), package
    requirements = metadata.requires("elastic-context") or []
    names = {canonical(re.split(r"[\s<>=!~;\[]", r, maxsplit=1)[0]) for r in requirements}
    assert names and names <= set(pins), names - set(pins)


def test_the_test_extra_holds_the_team_extra_so_its_install_stands_for_both():
    """The Makefile marks the team extra installed with the test extra (its TEST_STAMP recipe)."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert extras["team"] and set(extras["team"]) <= set(extras["test"]), set(extras["team"]) - set(extras["test"])
    plan = subprocess.run(["make", "-n", "-B", "install-test"], cwd=ROOT, capture_output=True, text=True, check=True)
    touched = [line for line in plan.stdout.splitlines() if line.startswith("touch ")]
    assert len(touched) == 1 and ".venv/.installed-team-" in touched[0], touched
