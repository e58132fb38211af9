"""The operations commands, for running the project as a team: `team-user`, `team-auth-config`
(the shared MLflow server's users), `cluster-certs` (the Dask cluster's TLS), `ui-urls` and `runs`
(from a `dvc exp show` row to its MLflow runs)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from elastic_context.errors import ConfigError, DataError


def training_view_url(base_url: str, experiment_id: str) -> str:
    """An experiment's page in MLflow 3's model-training view: its runs with their metric charts.
    The UI's own default is the GenAI view (traces), kept per browser; the query selects the other."""
    return f"{base_url.rstrip('/')}/#/experiments/{experiment_id}/runs?workflowType=machine_learning&compareRunsMode=CHART"


def _project_experiments(store: str | None):
    """(MLflow client, [(name, experiment)] of the training stages' experiments that exist, the store's URI)."""
    from mlflow.tracking import MlflowClient

    from elastic_context.tracking import STAGE_EXPERIMENTS, tracking_uri

    uri = store or tracking_uri()
    client = MlflowClient(tracking_uri=uri)
    found = [(name, client.get_experiment_by_name(name)) for name in STAGE_EXPERIMENTS.values()]
    return client, [(name, experiment) for name, experiment in found if experiment is not None], uri


MEMBER_PASSWORD_ENV = "ELASTIC_CONTEXT_MEMBER_PASSWORD"


def _cmd_team_user(args: argparse.Namespace) -> int:
    """A team member on the shared MLflow server (mlflow_users.add_member), as the admin whose
    credentials MLFLOW_TRACKING_USERNAME / _PASSWORD hold; the new password comes from an
    environment variable, never from the command line (shell history, process lists)."""
    import os

    from elastic_context import mlflow_users, tracking

    password = os.environ.get(args.password_env)
    if not password:
        raise ConfigError(f"{args.password_env}: not set; export the new member's password in it (never on the "
                          "command line)")
    uri = args.tracking_uri or tracking.tracking_uri()
    if not uri.startswith(("http://", "https://")):
        raise ConfigError(f"--tracking-uri {uri}: not a server; users live on `mlflow server --app-name basic-auth` "
                          "(make team-server)")
    print(json.dumps(mlflow_users.add_member(uri, args.name, password, args.role), indent=2))
    return 0


def _cmd_cluster_certs(args: argparse.Namespace) -> int:
    from elastic_context import cluster_tls

    for path in cluster_tls.write_certificates(Path(args.directory), args.host).values():
        print(path)
    return 0


def _cmd_team_auth_config(args: argparse.Namespace) -> int:
    from elastic_context import mlflow_users

    print(mlflow_users.write_auth_config(Path(args.directory)))
    return 0


def _cmd_ui_urls(args: argparse.Namespace) -> int:
    _, experiments, _ = _project_experiments(args.store)
    for name, experiment in experiments:
        print(f"{name}: {training_view_url(args.base_url, experiment.experiment_id)}")
    return 0


def _cmd_runs(args: argparse.Namespace) -> int:
    """The current MLflow runs of one DVC experiment (a `dvc exp show` row), one line each."""
    client, experiments, uri = _project_experiments(args.store)
    found = 0
    for name, experiment in experiments:
        runs = client.search_runs([experiment.experiment_id], filter_string="tags.superseded = 'false'",
                                  max_results=50_000, order_by=["attributes.run_name ASC"])
        for run in runs:
            if run.data.tags.get("dvc_exp_name", "") != (args.exp or ""):
                continue
            found += 1
            url = f"{args.base_url.rstrip('/')}/#/experiments/{experiment.experiment_id}/runs/{run.info.run_id}"
            print(f"{name}\t{run.info.run_name}\t{run.info.status}\t{url}")
    if not found:
        which = f"dvc_exp_name = {args.exp!r}" if args.exp else "no dvc_exp_name (the workspace's `dvc repro`)"
        raise DataError(f"no current MLflow run with {which} in {uri}")
    return 0


def add_commands(commands) -> None:
    member = commands.add_parser("team-user", help="add a team member to the shared MLflow server (basic-auth), as its "
                                                   "admin (MLFLOW_TRACKING_USERNAME/_PASSWORD)")
    member.add_argument("name", help="the member's user name")
    member.add_argument("--role", choices=("edit", "read"), required=True,
                        help="edit: may log runs into the project's experiments; read: may only read")
    member.add_argument("--tracking-uri", help="the server (default MLFLOW_TRACKING_URI)")
    member.add_argument("--password-env", default=MEMBER_PASSWORD_ENV,
                        help=f"the environment variable holding the new member's password (default {MEMBER_PASSWORD_ENV})")
    member.set_defaults(handler=_cmd_team_user)
    auth_config = commands.add_parser("team-auth-config", help="write the basic-auth config of the shared MLflow "
                                                               "server into DIR (outside git)")
    auth_config.add_argument("directory")
    auth_config.set_defaults(handler=_cmd_team_auth_config)
    certs = commands.add_parser("cluster-certs", help="write a CA and the Dask scheduler's, workers' and client's "
                                                      "TLS certificates into DIR (outside git; docs/cluster.md)")
    certs.add_argument("directory")
    certs.add_argument("--host", action="append", help="a name or IP the scheduler and workers are reached at "
                                                       "(repeatable; default: 127.0.0.1, localhost, this machine)")
    certs.set_defaults(handler=_cmd_cluster_certs)

    ui_urls = commands.add_parser("ui-urls", help="the project's experiments in the MLflow UI's model-training view")
    ui_urls.add_argument("--base-url", default="http://127.0.0.1:5000", help="where the UI is served")
    ui_urls.add_argument("--store", help="tracking URI (default: MLFLOW_TRACKING_URI or the repository's mlflow.db)")
    ui_urls.set_defaults(handler=_cmd_ui_urls)

    runs = commands.add_parser("runs", help="the MLflow runs of one DVC experiment (a `dvc exp show` row)")
    which = runs.add_mutually_exclusive_group(required=True)
    which.add_argument("--exp", help="the experiment's name, as `dvc exp show` lists it")
    which.add_argument("--workspace", action="store_true", help="the runs of the workspace's own `dvc repro`")
    runs.add_argument("--store", help="tracking URI (default: MLFLOW_TRACKING_URI or the repository's mlflow.db)")
    runs.add_argument("--base-url", default="http://127.0.0.1:5000", help="where the MLflow UI is served")
    runs.set_defaults(handler=_cmd_runs)
