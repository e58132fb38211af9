"""The shared MLflow server's users: the auth config its basic-auth app starts with, and team members
with EDIT or READ rights on the project's experiments (docs/cluster.md).

The server runs `mlflow server --app-name basic-auth` (`make team-server`, `team_server_command`)
over HTTPS, with a certificate from the project's CA (`dask_tls.write_server_certificate`);
clients trust that CA through MLFLOW_TRACKING_SERVER_CERT_PATH. Every request needs a
user's credentials (401 without, or with a wrong password), and a user may change only what their
permission allows (403). A user the admin created has no permission by default
(`default_permission = NO_PERMISSIONS`): a `read` member gets READ on the project's experiments, an
`edit` member EDIT (so it may log runs into them); a registered model's readers are granted on it
(`grant_model`), and whoever registers a model manages it. Clients, the pipeline's stages included, send the credentials of
`MLFLOW_TRACKING_USERNAME` / `MLFLOW_TRACKING_PASSWORD` or of `~/.mlflow/credentials`, which MLflow
reads itself: no password passes through params, tags, logs or dvc.lock.

Authentication costs one password-hash check per (member, password) and worker per
`AUTH_CACHE_TTL_S`, not one per request: MLflow's credential cache (`auth_cache_ttl_seconds`) is on.
Its staleness window: a password changed or a member deleted through the API is refused at once by
the worker that handled the change, and by the server's other workers once the TTL has passed; a
change made in the database directly, on every worker once it has passed (docs/cluster.md).

The store: SQLite files in the server's directory (the embedded default, for one person or a
small team; in write-ahead-log mode, so the workers' reads do not wait for a member's write), or a
PostgreSQL database (`database_uri`, `make team-server TEAM_DB=postgresql://…`) that holds both the
runs and the auth app's users, for a team whose members log at once.
"""

from __future__ import annotations

import configparser
import io
import sqlite3
from pathlib import Path

import shlex
import socket

from elastic_context.tracking import mlflow_runs
from elastic_context.team.https import SERVER_CERT, SERVER_KEY, write_server_certificate
from elastic_context.errors import ConfigError, TrackingError
from elastic_context.io import write_text_atomic

ROLES = ("edit", "read")  # what a team member may do with the project's experiments
# How long a worker trusts a checked password: the window in which a deleted member or an old
# password still works on the workers that did not handle the change. Short enough that an admin's
# removal holds within half a minute; long enough that a member's hash is checked about twice a minute.
AUTH_CACHE_TTL_S = 30
AUTH_CACHE_SIZE = 1000  # (member, password) entries a worker keeps: far above any team's size
# How long a stopping server waits for open connections: a member's MLflow client keeps its
# connection open between requests, and uvicorn would wait on it for good; the client retries what
# was cut, so a restart takes seconds (tests/test_team_server.py: no logged point is lost).
SHUTDOWN_GRACE_S = 3
DATABASE_SCHEMES = ("sqlite:///", "postgresql://", "postgresql+psycopg://")


def check_database_uri(uri: str) -> str:
    """`uri` if it names a store the team server can use (SQLite, or PostgreSQL with its driver
    installed: the `team` extra); a ConfigError naming it and what is wrong otherwise."""
    shown = uri.split("@", 1)[-1] if "@" in uri else uri  # never the password
    if not uri.startswith(DATABASE_SCHEMES):
        raise ConfigError(f"TEAM_DB {shown}: not a database URI the team server takes (allowed: "
                          f"{', '.join(DATABASE_SCHEMES)}…)")
    if uri.startswith("postgresql"):
        try:
            import psycopg  # noqa: F401  (SQLAlchemy 2.1's PostgreSQL driver)
        except ImportError:
            raise ConfigError(f"TEAM_DB {shown}: PostgreSQL needs its driver: pip install -e '.[team]' "
                              "(make team-server installs it)") from None
    return uri


# MLflow's job runner and its task consumers serve GenAI jobs (scorers, prompt optimisation) this
# project never submits; left on, they are nine more processes that take half a minute of CPU to start.
SERVER_ENV = {"MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}


def use_write_ahead_log(database: Path) -> None:
    """Put the SQLite file `database` (created where missing) in write-ahead-log mode, which the file
    keeps: readers and one writer proceed at once instead of locking the whole file per write, and a
    commit appends to the log instead of rewriting pages. It needs the file on a local disk (docs/cluster.md)."""
    connection = sqlite3.connect(database)
    try:
        connection.execute("PRAGMA journal_mode=WAL")
    finally:
        connection.close()


def write_auth_config(directory: Path, database_uri: str | None = None, cache_ttl_s: int = AUTH_CACHE_TTL_S) -> Path:
    """`directory`/basic_auth.ini (outside git): users in `database_uri` (default `directory`/users.db),
    no permission for anyone by default, checked passwords cached for `cache_ttl_s` per worker. It holds
    no password: the admin's comes from MLFLOW_AUTH_ADMIN_PASSWORD when the server first starts, and
    MLflow ships no default one. A user has no permission until one is granted."""
    config = configparser.ConfigParser()
    config["mlflow"] = {"default_permission": "NO_PERMISSIONS",
                        "database_uri": database_uri or f"sqlite:///{(Path(directory) / 'users.db').resolve()}",
                        "admin_username": "admin",
                        "authorization_function": "mlflow.server.auth:authenticate_request_basic_auth",
                        "auth_cache_ttl_seconds": str(cache_ttl_s), "auth_cache_max_size": str(AUTH_CACHE_SIZE)}
    text = io.StringIO()
    config.write(text)
    path = Path(directory) / "basic_auth.ini"
    write_text_atomic(path, text.getvalue())
    return path


def add_member(tracking_uri: str, username: str, password: str, role: str) -> dict:
    """Create `username` on the server with `password`; a member gets EDIT (`edit`) or READ (`read`)
    on each of the project's experiments (created, as the stages create them, where missing). The caller's own
    credentials (an admin's) come from the environment, as every MLflow client's do."""
    if role not in ROLES:
        raise ValueError(f"role {role!r}: allowed {', '.join(ROLES)}")
    from mlflow.server import get_app_client

    auth = get_app_client("basic-auth", tracking_uri=tracking_uri)
    try:
        auth.create_user(username, password)
        granted = []
        for name in sorted(set(mlflow_runs.STAGE_EXPERIMENTS.values())):
            _, experiment_id = mlflow_runs.open_experiment(name, tracking_uri)
            auth.grant_user_permission(username, "experiment", experiment_id, role.upper())
            granted.append(name)
    except TrackingError:
        raise
    except Exception as error:  # MLflow's REST errors: the server's own message names what is wrong
        raise TrackingError(f"MLflow server {tracking_uri}: {str(error).splitlines()[0][:300]}") from None
    return {"username": username, "role": role, f"{role}_on": granted}


MODEL_PERMISSIONS = ("READ", "EDIT", "MANAGE")


def grant_model(tracking_uri: str, username: str, model_name: str, permission: str) -> dict:
    """`permission` on registered model `model_name` for `username`, as an admin or the model's
    manager (whoever registered it): READ loads it, EDIT also moves its aliases."""
    if permission not in MODEL_PERMISSIONS:
        raise ConfigError(f"permission {permission!r}: allowed {', '.join(MODEL_PERMISSIONS)}")
    from mlflow.server import get_app_client

    auth = get_app_client("basic-auth", tracking_uri=tracking_uri)
    try:
        auth.grant_user_permission(username, "registered_model", model_name, permission)
    except Exception as error:  # MLflow's REST errors: the server's own message names what is wrong
        raise TrackingError(f"MLflow server {tracking_uri}: {str(error).splitlines()[0][:300]}") from None
    return {"username": username, "registered_model": model_name, "permission": permission}


PLAIN_HTTP = {"local": "plain HTTP on this machine only (127.0.0.1)",
              "proxy": "plain HTTP behind a TLS-terminating proxy that faces the network (docs/cluster.md)"}
LOOPBACK = ("127.0.0.1", "localhost", "::1")


def team_server_command(mlflow: str, directory: Path, host: str, port: int, tls_dir: Path | None = None,
                        cert_hosts: list[str] | None = None, plain_http: str | None = None,
                        workers: int | None = None, database_uri: str | None = None,
                        auth_cache_ttl_s: int = AUTH_CACHE_TTL_S) -> tuple[list[str], dict[str, str]]:
    """(the `mlflow server` command line of the team's server, the environment it adds): the
    basic-auth app with its credential cache, the runs and users in `database_uri` (default: SQLite
    files in `directory`), served artifacts in `directory`, HTTPS with the certificate in `tls_dir`
    (default `directory`/tls; written from the project's CA where missing, for `cert_hosts`).
    `plain_http` serves HTTP instead: `local` only on a loopback host, `proxy` behind a
    TLS-terminating proxy (`PLAIN_HTTP`)."""
    directory = Path(directory)
    if database_uri is not None:
        check_database_uri(database_uri)
    (directory / "artifacts").mkdir(parents=True, exist_ok=True)
    config = write_auth_config(directory, database_uri, auth_cache_ttl_s)
    if database_uri is None:
        for database in ("mlflow.db", "users.db"):
            use_write_ahead_log(directory / database)
    elif database_uri.startswith("sqlite:///"):
        use_write_ahead_log(Path(database_uri.removeprefix("sqlite:///")))
    command = [mlflow, "server", "--app-name", "basic-auth", "--host", host, "--port", str(port),
               "--backend-store-uri", database_uri or f"sqlite:///{directory.resolve() / 'mlflow.db'}",
               "--artifacts-destination", str((directory / "artifacts").resolve()), "--serve-artifacts"]
    if workers:
        command += ["--workers", str(workers)]
    uvicorn = f"--timeout-graceful-shutdown {SHUTDOWN_GRACE_S}"
    if plain_http is None:
        tls = Path(tls_dir) if tls_dir else directory / "tls"
        if not (tls / SERVER_CERT).is_file():
            named = [] if host in ("0.0.0.0", "::") else [host]
            write_server_certificate(tls, [*LOOPBACK[:2], socket.gethostname(), *named, *(cert_hosts or [])])
        uvicorn += (f" --ssl-certfile {shlex.quote(str((tls / SERVER_CERT).resolve()))}"
                    f" --ssl-keyfile {shlex.quote(str((tls / SERVER_KEY).resolve()))}")
    elif plain_http not in PLAIN_HTTP:
        raise ConfigError(f"plain HTTP {plain_http!r}: allowed {', '.join(PLAIN_HTTP)}")
    elif plain_http == "local" and host not in LOOPBACK:
        raise ConfigError(f"--host {host}: plain HTTP `local` serves 127.0.0.1 only, since every request carries a "
                          "member's password; serve HTTPS (the default), or `proxy` behind a TLS-terminating proxy")
    command += ["--uvicorn-opts", uvicorn]
    return command, {"MLFLOW_AUTH_CONFIG_PATH": str(config), **SERVER_ENV}
