"""The params commands: `check-params` (validate params.yaml and `dvc exp run -S` values before DVC
touches an output) and `profile` (a profile's `-S` arguments, or the params file it makes)."""

from __future__ import annotations

import argparse
from pathlib import Path

from elastic_context.errors import ConfigError


def _override_argument(dotted: str, value) -> str:
    """One `dvc exp run -S` value in Hydra's override syntax, without spaces (safe to word-split)."""
    if isinstance(value, list):
        return f"{dotted}=[{','.join(str(v) for v in value)}]"
    if isinstance(value, bool):
        return f"{dotted}={str(value).lower()}"
    return f"{dotted}={value}"


def _cmd_profile(args: argparse.Namespace) -> int:
    import yaml

    from elastic_context.config import profile_overrides, profile_params
    from elastic_context.io import write_text_atomic

    merged, _validated = profile_params(args.name, args.params, args.profiles_dir)
    overrides = profile_overrides(args.name, args.profiles_dir)
    if args.write:
        header = f"# params.yaml with profile {args.name!r} applied (elastic-context profile {args.name} --write)\n"
        write_text_atomic(Path(args.write), header + yaml.safe_dump(merged, sort_keys=False))
        return 0
    for dotted, value in overrides.items():
        print(f"-S {_override_argument(dotted, value)}")
    return 0


def _cmd_check_params(args: argparse.Namespace) -> int:
    """Validate params.yaml with `dvc exp run -S` overrides applied, as the stages will read it:
    run before DVC starts (make repro, make exp), so a bad value deletes no output."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from elastic_context.config import apply_overrides, load_raw_params, parse_params

    overrides = {}
    for text in args.set or []:
        try:
            (override,) = OverridesParser.create().parse_overrides([text])
        except Exception as error:  # noqa: BLE001 — Hydra's grammar errors name the text
            raise ConfigError(f"-S {text}: not a `key=value` override ({str(error).splitlines()[0]})") from None
        key = override.key_or_group
        if "." not in key:
            raise ConfigError(f"-S {text}: {key!r} is not allowed; allowed: section.key")
        overrides[key] = override.value()
    params = parse_params(apply_overrides(load_raw_params(args.params), overrides))
    if args.get:
        section, key = args.get.split(".", 1) if "." in args.get else (args.get, "")
        if section not in type(params).model_fields or key not in type(getattr(params, section)).model_fields:
            raise ConfigError(f"--get {args.get}: no such params key")
        print(getattr(getattr(params, section), key))
    return 0


def add_commands(commands) -> None:
    check = commands.add_parser("check-params", help="validate params.yaml (with `dvc exp run -S` values) before "
                                "DVC touches an output; one line naming the key where a value is bad")
    check.add_argument("--params", default="params.yaml", help="the params file (default params.yaml)")
    check.add_argument("-S", "--set", action="append", metavar="KEY=VALUE", help="a `dvc exp run -S` override")
    check.add_argument("--get", metavar="SECTION.KEY", help="print that key's validated value")
    check.set_defaults(handler=_cmd_check_params)

    profile = commands.add_parser(
        "profile", help="a params profile (default, paper, tiny, ...): print its `dvc exp run -S` arguments")
    profile.add_argument("name", help="profile name: default (params.yaml itself) or profiles/<name>.yaml")
    profile.add_argument("--params", default="params.yaml", help="the base params file (default params.yaml)")
    profile.add_argument("--profiles-dir", default="profiles", help="directory of profile overlays")
    profile.add_argument("--write", metavar="FILE", help="write the whole params file with the profile applied")
    profile.set_defaults(handler=_cmd_profile)
