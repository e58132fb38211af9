"""The team's MLflow server: its command, members and permissions (mlflow_server) and its HTTPS
certificate (https), signed by the project's CA (cluster/certificates.py)."""
