"""A test's new store begun from the run's migrated template is the store MLflow itself begins."""

import sqlite3

from mlflow.tracking import MlflowClient

import stores


def schema(path) -> tuple[dict, list]:
    """Each table's and index's definition as the set of its clauses (MLflow's migrations order a
    table's constraints differently from one process to the next), and the migration it is at."""
    with sqlite3.connect(path) as db:
        definitions = {name: frozenset(part.strip() for part in (sql or "").split(", \n"))
                       for name, sql in db.execute("SELECT name, sql FROM sqlite_master")}
        return definitions, db.execute("SELECT version_num FROM alembic_version").fetchall()


def test_a_store_begun_from_the_template_has_mlflows_own_schema_and_its_default_experiment_beside_it(
        tmp_path, empty_store_template, monkeypatch):
    fresh, begun = tmp_path / "fresh", tmp_path / "begun"
    fresh.mkdir(), begun.mkdir()
    monkeypatch.chdir(fresh)  # MLflow puts the Default experiment's artifacts under the working directory
    stores.migrated_empty_store(fresh)
    uri = stores.begin_store(empty_store_template, begun)
    assert uri == f"sqlite:///{begun / 'mlflow.db'}" and schema(begun / "mlflow.db") == schema(fresh / "mlflow.db")
    (default,) = MlflowClient(tracking_uri=uri).search_experiments()
    (made_by_mlflow,) = MlflowClient(tracking_uri=f"sqlite:///{fresh / 'mlflow.db'}").search_experiments()
    assert default.name == made_by_mlflow.name == "Default"
    assert default.artifact_location == str(begun / "mlruns" / "0")
    assert made_by_mlflow.artifact_location == str(fresh / "mlruns" / "0")
