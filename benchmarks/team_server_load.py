"""The team server under a team's load: K members logging at once, each with their own credentials.

    python benchmarks/team_server_load.py [--members 1 4 8] [--rates 0 45] [--epochs 40] [--out benchmarks/records/team_server_load.json]
    python benchmarks/team_server_load.py --reference   # the same load on a plain `mlflow server`, no auth app
    python benchmarks/team_server_load.py --gunicorn-threads 4 --caches 30   # the team server under gunicorn

For each store (SQLite files; a PostgreSQL server of Debian's on 127.0.0.1) and each credential-cache
setting (off: every request checks its password hash; on: `mlflow_server.AUTH_CACHE_TTL_S`), starts
`elastic-context team-server` as `make team-server` does (basic-auth, HTTPS, MLflow's default
workers; tests/servers.py, as the tests start it), adds K members (EDIT on one experiment), and runs
K member processes side by side. Each member, with MLflow's own client, does what a training stage
does and the chatty calls around it:
- starts a run and logs its params and tags;
- logs one metric point per epoch, one `log_metric` request each, for `--epochs` epochs, and the
  same epochs again in one `log_batch` (as the stages batch them);
- logs a model (create, upload its weights, finalize), registers a version of it and moves its
  model's `champion` alias to that version;
- ends the run.
Each member sends its requests as fast as its answers come (rate 0: the server's capacity, every member
always waiting on it), or paced, the team offering `--rates` requests per second in all: each member
sends its i-th request at i·K/rate seconds, the members' schedules evenly staggered, and a request
that falls behind its slot goes as soon as the member's previous one is answered. Every request is
timed at MLflow's HTTP layer (`mlflow.utils.rest_utils.http_request`), from its slot where paced (so a
server that falls behind shows in the latencies, not only in the rate). Afterwards
the admin counts each run's points: one missing is *lost*. Prints a Markdown table (store, cache, K,
offered rate, requests, wall, requests/s of all members together, p50 and p95 latency, client
errors, lost points) and writes every row as JSON. `--reference` puts the same load on MLflow's own server without the
auth app (`mlflow server`, HTTPS with the same kind of certificate, SQLite in write-ahead-log mode,
4 workers, no job runners; members send no password): what MLflow itself costs on this machine,
before any authentication (records/team_server_reference.json). The traffic stays on 127.0.0.1 and
every loop is bounded.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

EXPERIMENT = "team-load"


def member(spec: dict) -> dict:
    """One member's session (in its own process): the calls above, each timed; errors counted."""
    # Telemetry off: offline, MLflow's telemetry thread unsets its session variable in os.environ while
    # `requests` iterates it, which fails a request now and then (a KeyError) on this machine only.
    os.environ.update(MLFLOW_TRACKING_URI=spec["url"], MLFLOW_TRACKING_SERVER_CERT_PATH=spec["ca"],
                      MLFLOW_TRACKING_USERNAME=spec["name"], MLFLOW_TRACKING_PASSWORD=spec["password"],
                      MLFLOW_DISABLE_TELEMETRY="true")
    from mlflow import MlflowClient
    from mlflow.entities import LoggedModelStatus, Metric
    from mlflow.utils import rest_utils

    latencies, endpoints, spans, errors = [], [], [], []
    sent = rest_utils.http_request
    interval, schedule = spec["interval_s"], {}

    def timed(host_creds, endpoint, *args, **kwargs):
        started = time.perf_counter()
        if interval:  # paced: wait for this request's slot; one behind its slot is timed from the slot
            started = schedule["start"] + len(latencies) * interval
            time.sleep(max(0.0, started - time.perf_counter()))
        at = time.time() - (time.perf_counter() - started)
        try:
            return sent(host_creds, endpoint, *args, **kwargs)
        finally:
            latencies.append(time.perf_counter() - started)
            endpoints.append(endpoint.split("/mlflow/", 1)[-1].split("/mlflow-artifacts/", 1)[-1][:60])
            spans.append((at, time.time()))

    client = MlflowClient()
    client.get_experiment(spec["experiment_id"])  # signed in: the server has checked this member's password
    rest_utils.http_request = timed
    ready, go = Path(spec["ready"]), Path(spec["go"])
    ready.write_text("imported")  # then wait for every member: the load starts for all at once
    deadline = time.monotonic() + 300
    while not go.exists() and time.monotonic() < deadline:
        time.sleep(0.05)

    def attempt(call, *args, **kwargs):
        try:
            return call(*args, **kwargs)
        except Exception as error:  # a client error is what this benchmark counts
            errors.append(f"{getattr(call, '__name__', call)}: {str(error).splitlines()[0][:200]}")
            return None

    started, cpu_started = time.perf_counter(), time.process_time()
    schedule["start"] = started + spec["phase"] * interval
    run = attempt(client.create_run, spec["experiment_id"], run_name=spec["name"], tags={"member": spec["name"]})
    if run is not None:
        run_id = run.info.run_id
        for key, value in (("epochs", spec["epochs"]), ("lr", 0.01), ("hidden", 8)):
            attempt(client.log_param, run_id, key, value)
        for epoch in range(spec["epochs"]):
            attempt(client.log_metric, run_id, "epoch_loss", 1.0 / (epoch + 1), step=epoch)
        stamp = int(time.time() * 1000)
        attempt(client.log_batch, run_id, metrics=[Metric("batch_loss", 1.0 / (e + 1), stamp, e)
                                                   for e in range(spec["epochs"])])
        model = attempt(client.create_logged_model, spec["experiment_id"], name="net", source_run_id=run_id)
        if model is not None:
            weights = Path(tempfile.mkdtemp()) / "weights"
            weights.mkdir()
            (weights / "net.pt").write_bytes(os.urandom(20_000))
            attempt(client.log_model_artifacts, model.model_id, str(weights))
            attempt(client.finalize_logged_model, model.model_id, LoggedModelStatus.READY)
            name = f"load-{spec['name']}"
            attempt(client.create_registered_model, name)
            version = attempt(client.create_model_version, name, f"models:/{model.model_id}", run_id=run_id,
                              model_id=model.model_id)
            if version is not None:
                attempt(client.set_registered_model_alias, name, "champion", version.version)
        attempt(client.set_terminated, run_id)
    return {"member": spec["name"], "run_id": None if run is None else run.info.run_id, "latencies_s": latencies,
            "endpoints": endpoints,
            "first_s": min(a for a, _ in spans), "last_s": max(b for _, b in spans), "errors": errors,
            "wall_s": time.perf_counter() - started, "cpu_s": time.process_time() - cpu_started}


def add_members(url: str, ca: Path, admin_password: str | None, count: int) -> tuple[str, list[dict]]:
    """The experiment's id and `count` members (name, password) with EDIT on it, added by the admin
    (`admin_password` None: a server without users, whose members' passwords go unread)."""
    import secrets

    os.environ.update(MLFLOW_TRACKING_URI=url, MLFLOW_TRACKING_SERVER_CERT_PATH=str(ca),
                      MLFLOW_TRACKING_USERNAME="admin", MLFLOW_TRACKING_PASSWORD=admin_password or "")
    from mlflow import MlflowClient
    from mlflow.server import get_app_client

    client = MlflowClient()
    auth = None if admin_password is None else get_app_client("basic-auth", tracking_uri=url)
    experiment = client.get_experiment_by_name(EXPERIMENT)
    experiment_id = experiment.experiment_id if experiment else client.create_experiment(EXPERIMENT)
    members = []
    for index in range(count):
        name, password = f"member{index}-{secrets.token_hex(3)}", secrets.token_urlsafe(12)
        if auth is not None:
            auth.create_user(name, password)
            auth.grant_user_permission(name, "experiment", experiment_id, "EDIT")
        members.append({"name": name, "password": password})
    return experiment_id, members


def lost_points(results: list[dict], epochs: int) -> int:
    """Points the admin does not find: per run, `epochs` of each metric are expected."""
    from mlflow import MlflowClient

    client, lost = MlflowClient(), 0
    for result in results:
        if result["run_id"] is None:
            lost += 2 * epochs
            continue
        for key in ("epoch_loss", "batch_loss"):
            steps = {m.step for m in client.get_metric_history(result["run_id"], key)}
            lost += epochs - len(steps & set(range(epochs)))
    return lost


def tree_cpu_s(pid: int) -> float:
    """CPU seconds (user + system) of a process and all its children so far."""
    import psutil

    root = psutil.Process(pid)
    return sum(sum(p.cpu_times()[:2]) for p in [root, *root.children(recursive=True)] if p.is_running())


def one_load(url: str, ca: Path, admin_password: str, count: int, epochs: int, scratch: Path, server_pid: int,
             rate: float = 0) -> dict:
    """`count` member processes at once, offering `rate` requests/s in all (0: as fast as answered); their
    requests, latencies, errors and lost points, and the CPU the server and the members spent (they
    share this machine's cores)."""
    experiment_id, members = add_members(url, ca, admin_password, count)
    go = scratch / f"go-{count}-{rate}"
    specs = [{**m, "url": url, "ca": str(ca), "experiment_id": experiment_id, "epochs": epochs,
              "interval_s": count / rate if rate else 0.0, "phase": index / count,
              "ready": str(scratch / f"{m['name']}.ready"), "go": str(go)} for index, m in enumerate(members)]
    outputs = [scratch / f"{m['name']}.json" for m in members]
    processes = [subprocess.Popen([sys.executable, __file__, "--member", json.dumps(spec), "--member-out", str(out)])
                 for spec, out in zip(specs, outputs)]
    deadline = time.monotonic() + 300
    while not all(Path(spec["ready"]).exists() for spec in specs) and time.monotonic() < deadline:
        time.sleep(0.05)
    server_cpu = tree_cpu_s(server_pid)
    go.write_text("go")
    for process in processes:
        process.wait(timeout=1800)
    server_cpu = tree_cpu_s(server_pid) - server_cpu
    results = [json.loads(out.read_text()) for out in outputs]
    # from the first request of any member to the last one's answer: the members' imports do not count
    wall = max(r["last_s"] for r in results) - min(r["first_s"] for r in results)
    latencies = np.concatenate([r["latencies_s"] for r in results]) * 1000
    endpoints = [e for r in results for e in r["endpoints"]]
    by_endpoint = {}
    for endpoint in sorted(set(endpoints)):
        mine = latencies[[e == endpoint for e in endpoints]]
        by_endpoint[endpoint] = {"requests": int(mine.size), "p50_ms": float(np.percentile(mine, 50)),
                                 "p95_ms": float(np.percentile(mine, 95))}
    return {"members": count, "offered_per_s": rate or None, "requests": int(latencies.size), "wall_s": wall,
            "requests_per_s": float(latencies.size / wall), "p50_ms": float(np.percentile(latencies, 50)),
            "p95_ms": float(np.percentile(latencies, 95)), "client_errors": sum(len(r["errors"]) for r in results),
            "errors": [e for r in results for e in r["errors"]][:5], "lost_points": lost_points(results, epochs),
            "server_cpu_s": server_cpu, "members_cpu_s": sum(r["cpu_s"] for r in results),
            "server_cpu_ms_per_request": 1000 * server_cpu / latencies.size, "by_endpoint": by_endpoint}


def settled(server, window_s: float = 2.0, idle_share: float = 0.1, timeout_s: float = 120) -> float:
    """Seconds until the server's processes (its workers, MLflow's job consumers) use under `idle_share`
    of a core over `window_s`: their start-up imports are done, so the load meets a server, not its start."""
    import psutil

    started = time.monotonic()
    root = psutil.Process(server.process.pid)
    while time.monotonic() - started < timeout_s:
        processes = [root, *root.children(recursive=True)]
        before = sum(sum(p.cpu_times()[:2]) for p in processes if p.is_running())
        time.sleep(window_s)
        after = sum(sum(p.cpu_times()[:2]) for p in processes if p.is_running())
        if after - before < idle_share * window_s:
            break
    return time.monotonic() - started


class CommandServer:
    """A server this benchmark starts from its own command line (`command`, `env`), at `url`, trusting `ca`."""

    admin_password: str | None = None  # None: a server without users
    command: list[str]
    env: dict[str, str]

    def __init__(self, directory: Path):
        from servers import free_port

        self.directory, port = directory, free_port()
        self.port, self.url = port, f"https://127.0.0.1:{port}"

    def start(self) -> None:
        import ssl

        from servers import start, wait_until_healthy

        log = self.directory / "server.log"
        self.process = start(self.command, log, env=self.env)
        wait_until_healthy(f"{self.url}/health", self.process, log,
                           context=lambda: ssl.create_default_context(cafile=self.ca))

    def stop(self) -> None:
        from servers import stop

        stop(self.process)


class ReferenceServer(CommandServer):
    """MLflow's own `mlflow server` without the auth app, otherwise as the team server runs: HTTPS with a
    certificate from a new project CA, SQLite in write-ahead-log mode, 4 workers, no job runners."""

    def __init__(self, directory: Path):
        from elastic_context.team import mlflow_server
        from elastic_context.team.https import SERVER_CERT, SERVER_KEY, write_server_certificate

        super().__init__(directory)
        tls = directory / "tls"
        write_server_certificate(tls, ["127.0.0.1", "localhost"])
        (directory / "artifacts").mkdir(parents=True, exist_ok=True)
        mlflow_server.use_write_ahead_log(directory / "mlflow.db")
        self.ca = tls / "ca.pem"
        self.command = [str(Path(sys.executable).with_name("mlflow")), "server", "--host", "127.0.0.1", "--port",
                        str(self.port), "--backend-store-uri", f"sqlite:///{directory / 'mlflow.db'}",
                        "--artifacts-destination", str(directory / "artifacts"), "--serve-artifacts",
                        "--uvicorn-opts", f"--ssl-certfile {tls / SERVER_CERT} --ssl-keyfile {tls / SERVER_KEY}"]
        self.env = {**os.environ, **mlflow_server.SERVER_ENV}


class GunicornTeamServer(CommandServer):
    """The team server's own command (`mlflow_server.team_server_command`: basic-auth, its cache, the store,
    HTTPS), served by gunicorn's threaded workers, which keep a connection open between requests,
    instead of uvicorn's: MLflow's other way to serve the same Flask app."""

    def __init__(self, directory: Path, database_uri: str | None, cache_s: int, workers: int | None, threads: int):
        import secrets

        from elastic_context.team import mlflow_server
        from elastic_context.team.https import SERVER_CERT, SERVER_KEY

        super().__init__(directory)
        state = directory / "state"
        state.mkdir(parents=True, exist_ok=True)
        command, env = mlflow_server.team_server_command(str(Path(sys.executable).with_name("mlflow")), state,
                                                        "127.0.0.1", self.port, workers=workers,
                                                        database_uri=database_uri, auth_cache_ttl_s=cache_s)
        tls, at = state / "tls", command.index("--uvicorn-opts")
        command[at:at + 2] = ["--gunicorn-opts", f"--certfile {tls / SERVER_CERT} --keyfile {tls / SERVER_KEY} "
                                                 f"--worker-class gthread --threads {threads} --keep-alive 30"]
        self.command, self.ca, self.admin_password = command, tls / "ca.pem", secrets.token_urlsafe(12)
        self.env = {**os.environ, **env, "MLFLOW_FLASK_SERVER_SECRET_KEY": secrets.token_hex(16),
                    "MLFLOW_AUTH_ADMIN_PASSWORD": self.admin_password}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument("--rates", type=float, nargs="+", default=[0, 45],
                        help="requests/s the team offers in all; 0: each member as fast as answered (default: 0 and "
                             "45, the issue's bar: 10 x the 4.5 requests/s of 8 members before the cache)")
    parser.add_argument("--epochs", type=int, default=None,
                        help="metric points per member, one request each (default: params.yaml's train_sim.epochs)")
    parser.add_argument("--workers", type=int, default=None, help="the server's workers (default: the team server's)")
    parser.add_argument("--caches", type=int, nargs="+", help="credential-cache TTLs [s] to measure (default: 0 and "
                                                               "mlflow_server.AUTH_CACHE_TTL_S)")
    parser.add_argument("--stores", nargs="+", default=["sqlite", "postgresql"], choices=["sqlite", "postgresql"])
    parser.add_argument("--gunicorn-threads", type=int, help="serve the team server by gunicorn's threaded workers "
                                                             "(this many threads each) instead of uvicorn's")
    parser.add_argument("--reference", action="store_true",
                        help="the same load on a plain `mlflow server` without the auth app, instead of the team server")
    parser.add_argument("--out", type=Path, help="default: records/team_server_load.json; with --reference "
                                                 "records/team_server_reference.json; with --gunicorn-threads "
                                                 "records/team_server_gunicorn.json")
    parser.add_argument("--member", help=argparse.SUPPRESS)
    parser.add_argument("--member-out", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.member:
        args.member_out.write_text(json.dumps(member(json.loads(args.member))))
        return 0

    from elastic_context.tracking import machine
    from elastic_context.team import mlflow_server
    from elastic_context.config import load_params
    from servers import TeamServer, postgres_server

    if args.epochs is None:
        args.epochs = load_params(HERE.parent / "params.yaml").train_sim.epochs
    variant = "reference" if args.reference else "gunicorn" if args.gunicorn_threads else "load"
    args.out = args.out or HERE / "records" / f"team_server_{variant}.json"
    if args.reference:  # one server, no users: its store is SQLite and there is no credential cache
        args.stores, args.caches = ["sqlite"], [None]

    rows = []
    for store in args.stores:
        for cache_s in args.caches or (0, mlflow_server.AUTH_CACHE_TTL_S):
            # a new database for each server: each creates its own admin
            with (postgres_server() if store == "postgresql" else contextlib.nullcontext(None)) as database:
                scratch = Path(tempfile.mkdtemp(prefix="team-load-"))
                server = (ReferenceServer(scratch) if args.reference
                          else GunicornTeamServer(scratch, database, cache_s, args.workers, args.gunicorn_threads)
                          if args.gunicorn_threads else TeamServer(scratch, database, cache_s, workers=args.workers))
                server.start()
                label = "no auth app" if args.reference else f"cache {cache_s} s"
                print(f"{store} server, {label}: settled {settled(server):.0f} s after it answered", flush=True)
                try:
                    for count, rate in [(count, rate) for rate in args.rates for count in args.members]:
                        row = {"store": store, "auth": not args.reference, "cache_ttl_s": cache_s,
                               **one_load(server.url, server.ca, server.admin_password, count, args.epochs, scratch,
                                           server.process.pid, rate)}
                        rows.append(row)
                        offered = f"{rate:g}/s" if rate else "max"
                        print(f"{store:>10} {label}  K = {count}, offered {offered}: "
                              f"{row['requests_per_s']:6.1f} req/s, p50 "
                              f"{row['p50_ms']:6.1f} ms, p95 {row['p95_ms']:6.1f} ms, errors {row['client_errors']}, "
                              f"lost {row['lost_points']}; CPU: server {row['server_cpu_ms_per_request']:.0f} ms a request, members "
                              f"{row['members_cpu_s']:.0f} s, server {row['server_cpu_s']:.0f} s", flush=True)
                finally:
                    server.stop()
    print("\n| store | credential cache | members | offered [req/s] | requests | wall [s] | requests/s | p50 [ms] | "
          "p95 [ms] | client errors | lost points |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for row in rows:
        cache = {0: "off", None: "no auth app"}.get(row["cache_ttl_s"], f"{row['cache_ttl_s']} s")
        offered = f"{row['offered_per_s']:g}" if row["offered_per_s"] else "as answered"
        print(f"| {row['store']} | {cache} | {row['members']} | {offered} | {row['requests']} | {row['wall_s']:.1f} | "
              f"{row['requests_per_s']:.1f} | {row['p50_ms']:.0f} | {row['p95_ms']:.0f} | {row['client_errors']} | "
              f"{row['lost_points']} |")
    record = {"machine": f"{machine.cpu_description()}, {os.cpu_count()} cores", "python": platform.python_version(),
              "server": {"reference": "mlflow server, no auth app",
                         "gunicorn": f"the team server's command, gunicorn gthread x {args.gunicorn_threads} threads",
                         "load": "elastic-context team-server"}[variant],
              "server_workers": args.workers or "MLflow's default",
              "epochs": args.epochs, "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"\n{record['machine']}; written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
