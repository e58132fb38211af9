"""The shared MLflow server's users: the auth config its basic-auth app starts with, and team members
with EDIT or READ rights on the project's experiments (docs/cluster.md).

The server runs `mlflow server --app-name basic-auth` (`make team-server`): every request needs a
user's credentials (401 without, or with a wrong password), and a user may change only what their
permission allows (403). Everyone may read (`default_permission = READ`); EDIT on an experiment
lets a member log runs into it. Clients, the pipeline's stages included, send the credentials of
`MLFLOW_TRACKING_USERNAME` / `MLFLOW_TRACKING_PASSWORD` or of `~/.mlflow/credentials`, which MLflow
reads itself: no password passes through params, tags, logs or dvc.lock.
"""

from __future__ import annotations

import configparser
import io
from pathlib import Path

from elastic_context import tracking
from elastic_context.errors import TrackingError
from elastic_context.io import write_text_atomic

ROLES = ("edit", "read")  # what a team member may do with the project's experiments


def write_auth_config(directory: Path) -> Path:
    """`directory`/basic_auth.ini (outside git): users in `directory`/users.db, READ for everyone by
    default. It holds no password: the admin's comes from MLFLOW_AUTH_ADMIN_PASSWORD when the server
    first starts, and MLflow ships no default one."""
    config = configparser.ConfigParser()
    config["mlflow"] = {"default_permission": "READ",
                        "database_uri": f"sqlite:///{(Path(directory) / 'users.db').resolve()}",
                        "admin_username": "admin",
                        "authorization_function": "mlflow.server.auth:authenticate_request_basic_auth"}
    text = io.StringIO()
    config.write(text)
    path = Path(directory) / "basic_auth.ini"
    write_text_atomic(path, text.getvalue())
    return path


def add_member(tracking_uri: str, username: str, password: str, role: str) -> dict:
    """Create `username` on the server with `password`; an `edit` member gets EDIT on each of the
    project's experiments (created, as the stages create them, where missing). The caller's own
    credentials (an admin's) come from the environment, as every MLflow client's do."""
    if role not in ROLES:
        raise ValueError(f"role {role!r}: allowed {', '.join(ROLES)}")
    from mlflow.server import get_app_client

    auth = get_app_client("basic-auth", tracking_uri=tracking_uri)
    try:
        auth.create_user(username, password)
        granted = []
        if role == "edit":
            for name in sorted(set(tracking.STAGE_EXPERIMENTS.values())):
                _, experiment_id = tracking.open_experiment(name, tracking_uri)
                auth.grant_user_permission(username, "experiment", experiment_id, "EDIT")
                granted.append(name)
    except TrackingError:
        raise
    except Exception as error:  # MLflow's REST errors: the server's own message names what is wrong
        raise TrackingError(f"MLflow server {tracking_uri}: {str(error).splitlines()[0][:300]}") from None
    return {"username": username, "role": role, "edit_on": granted}
