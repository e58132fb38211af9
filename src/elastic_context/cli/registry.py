"""The model-registry commands: `promote` (register a variant's chosen run, move an alias) and
`predict` (a registered or logged model's forecast, as `mlflow models serve` answers it)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from elastic_context.errors import DataError


def _client(uri: str | None):
    from mlflow.tracking import MlflowClient

    from elastic_context.tracking import mlflow_runs

    return MlflowClient(tracking_uri=uri or mlflow_runs.tracking_uri())


def _cmd_promote(args: argparse.Namespace) -> int:
    from elastic_context.registry import promote

    if args.family == "sim":
        if args.n_ec is not None or args.split is not None:
            raise DataError("promote sim: --n-ec and --split are for real models; a sim variant names its n_EC (ec<n>)")
        variant = promote.Variant("sim", {"variant": args.name})
    else:
        if args.n_ec is None:
            raise DataError("promote real: --n-ec is required (the n_EC of the model to promote)")
        variant = promote.Variant("real", {"split": args.split or "stitch", "model": args.name, "n_ec": str(args.n_ec)})
    client = _client(args.tracking_uri)
    choice = promote.choose(client, variant, args.exp, args.seed)
    version = promote.register(client, choice, args.alias)
    s = choice.summary
    uri = f"models:/{variant.registered_name}@{args.alias}"
    print(f"promoted {variant.family} {variant.describe()}: {variant.registered_name} version {version.version} "
          f"is now @{args.alias}")
    print(f"  the variant: test force MSE {s.get('test/force_mse', float('nan')):.4g} N² over "
          f"{s.get('test/textiles', 0):.0f} textiles (95 % textile bootstrap {s.get('test/force_mse_ci_low', float('nan')):.4g}"
          f"–{s.get('test/force_mse_ci_high', float('nan')):.4g}), {s.get('test/runs', 0):.0f} runs "
          f"(summary run {choice.summary_run_id})")
    print(f"  the rule: {choice.rule}")
    print(f"  chosen: {choice.run.info.run_name} (run {choice.run.info.run_id}, model {choice.model.model_id}): {choice.reason}")
    print(f"  load it: mlflow.pyfunc.load_model(\"{uri}\")")
    return 0


def _cmd_predict(args: argparse.Namespace) -> int:
    import mlflow
    from mlflow.pyfunc.scoring_server import infer_and_parse_data, predictions_to_json

    from elastic_context.registry import promote

    uri = promote.resolve(_client(args.tracking_uri), args.model)
    try:
        request = json.loads(Path(args.input).read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise DataError(f"{args.input}: not a readable JSON request ({error})") from None
    model = mlflow.pyfunc.load_model(uri)
    try:
        data = infer_and_parse_data(request, model.metadata.get_input_schema())
    except Exception as error:  # MLflow's parser raises MlflowException for malformed payloads
        raise DataError(f"{args.input}: {str(error).splitlines()[0][:300]}") from None
    predictions_to_json(model.predict(data), sys.stdout)
    print()
    return 0


def add_commands(commands) -> None:
    promote = commands.add_parser("promote", help="register a variant's chosen run under a stable name and move an "
                                                  "alias (default champion) to it (docs/experiments.md)")
    promote.add_argument("family", choices=("sim", "real"))
    promote.add_argument("name", help="sim: the variant (baseline, oracle, ec<n>); real: the model (mlp, ec_curve)")
    promote.add_argument("--n-ec", type=int, help="real: the model's n_EC")
    promote.add_argument("--split", help="real: the split (default stitch)")
    promote.add_argument("--seed", type=int, help="real: the fold to register (default: the lowest seed)")
    promote.add_argument("--alias", default="champion")
    promote.add_argument("--exp", help="the runs of this DVC experiment (default: the workspace's `dvc repro`)")
    promote.add_argument("--tracking-uri", help="the store (default MLFLOW_TRACKING_URI or the repository's mlflow.db)")
    promote.set_defaults(handler=_cmd_promote)

    predict = commands.add_parser("predict", help="a model's forecast for a JSON request, as `mlflow models serve` "
                                                  "answers POST /invocations")
    predict.add_argument("model", help="models:/<name>@<alias>, models:/<name>/<version> or models:/<model id>")
    predict.add_argument("--input", required=True, help="the request: {\"dataframe_records\": …} for a real model, "
                                                         "{\"inputs\": {…}} for the EC-GNN (docs/experiments.md)")
    predict.add_argument("--tracking-uri", help="the store (default MLFLOW_TRACKING_URI or the repository's mlflow.db)")
    predict.set_defaults(handler=_cmd_predict)
