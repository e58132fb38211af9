"""tools/uv_install.py: uv installs from the package sources pip is configured with, pip's order of precedence kept."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import uv_install  # noqa: E402  (tools/uv_install.py: the Makefile's installer, not a package module)

# `pip config list` as this machine prints it, with an `install` section, a section of another command and
# an environment variable overriding a file's value.
CONFIG_LIST = """\
:env:.cert='/etc/ssl/certs/ca-certificates.crt'
:env:.find-links='/opt/wheels'
download.find-links='/elsewhere'
global.constraint='/etc/xdg/pip/constraints.txt'
global.extra-index-url='file:///opt/pypi/simple file:///opt/pypi-more/simple'
global.find-links='/opt/old-wheels'
global.index-url='https://mirror.example/simple'
install.index-url='https://install-mirror.example/simple'
"""


def test_what_pip_install_reads_of_its_configuration_with_the_environment_last():
    assert uv_install.pip_settings(CONFIG_LIST) == {
        "constraint": "/etc/xdg/pip/constraints.txt",
        "extra-index-url": "file:///opt/pypi/simple file:///opt/pypi-more/simple",
        "find-links": "/opt/wheels",  # PIP_FIND_LINKS over pip.conf; download's own section is not install's
        "index-url": "https://install-mirror.example/simple",  # [install] over [global]
        "cert": "/etc/ssl/certs/ca-certificates.crt",
    }


def test_the_sources_become_uv_flags_one_per_item_with_every_index_considered_together():
    flags = uv_install.uv_flags(uv_install.pip_settings(CONFIG_LIST))
    assert flags == ["--index-strategy", "unsafe-best-match",
                     "--index-url", "https://install-mirror.example/simple",
                     "--extra-index-url", "file:///opt/pypi/simple", "--extra-index-url", "file:///opt/pypi-more/simple",
                     "--find-links", "/opt/wheels",
                     "--constraint", "/etc/xdg/pip/constraints.txt"]
    assert uv_install.uv_flags(uv_install.pip_settings(":env:.no-index='true'\n"))[-1] == "--no-index"
    assert uv_install.uv_flags({}) == ["--index-strategy", "unsafe-best-match"]  # no configuration: PyPI alone


def test_the_makefiles_installs_go_through_it():
    plan = subprocess.run(["make", "-n", "-B", "install-test"], cwd=ROOT, capture_output=True, text=True, check=True)
    installs = [line for line in plan.stdout.splitlines() if "install" in line.replace(".installed-", "")]
    assert installs == [".venv/bin/pip install --quiet uv==0.13.15",
                        ".venv/bin/python tools/uv_install.py --quiet -c requirements.lock -e '.[test]'"], installs
