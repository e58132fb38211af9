"""Where the work runs: local processes or a Dask cluster (compute), the cluster's mutual TLS (dask_tls)
and the certificate builder it shares with the team server's HTTPS (certificates)."""
