"""`uv pip install ARGS` into the Python that runs this, from the package sources pip is configured with.

The Makefile installs with uv rather than pip: on the 2-core CI machine a new venv's locked test install
took pip 75 s, mostly fetching PyPI's pages one after the other, and uv 15 s, its own install and the
venv's included (benchmarks/install.py, benchmarks/records/install_uv.json). uv reads
none of pip's configuration, and a machine's own wheel folders and package indexes live there (this
one's CPU build of torch among them: `torch==2.13.0+cpu` is on no public index). So this reads `pip
config list` and hands uv the same sources as flags, considering every index's versions together as
pip does, and PyPI besides unless pip was told otherwise. Usage, from the Makefile:

    .venv/bin/python tools/uv_install.py -c requirements.lock -e '.[test]'
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys

# pip's option -> uv's flag; each takes a whitespace-separated list, as in pip.conf.
LIST_OPTIONS = {"index-url": "--index-url", "extra-index-url": "--extra-index-url",
                "find-links": "--find-links", "constraint": "--constraint"}
TRUE = {"1", "true", "yes", "on"}


def pip_settings(config_list: str) -> dict[str, str]:
    """What `pip install` would use of `pip config list`'s lines (`global.find-links='/opt/wheels'`,
    `:env:.no-index='1'`), as option -> value: pip reads the `global` section, then `install`'s, then
    its PIP_* variables (`:env:`), each overriding the one before; other commands' sections are not its."""
    sections: dict[str, dict[str, str]] = {"global": {}, "install": {}, ":env:": {}}
    for line in config_list.splitlines():
        key, sep, value = line.partition("=")
        section, dot, option = key.rpartition(".")
        if sep and dot and section in sections:
            sections[section][option] = ast.literal_eval(value)
    return {option: value for options in sections.values() for option, value in options.items()}


def uv_flags(settings: dict[str, str]) -> list[str]:
    flags = ["--index-strategy", "unsafe-best-match"]
    for option, flag in LIST_OPTIONS.items():
        for item in settings.get(option, "").split():
            flags += [flag, item]
    if settings.get("no-index", "").lower() in TRUE:
        flags.append("--no-index")
    return flags


def main(argv: list[str]) -> int:
    listed = subprocess.run([sys.executable, "-m", "pip", "config", "list"], capture_output=True, text=True,
                            check=True).stdout
    settings = pip_settings(listed)
    from uv import find_uv_bin

    env = dict(os.environ)
    if "cert" in settings:
        env.setdefault("SSL_CERT_FILE", settings["cert"])
    command = [find_uv_bin(), "pip", "install", "--python", sys.executable, *uv_flags(settings), *argv]
    return subprocess.run(command, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
