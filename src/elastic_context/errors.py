"""The project's own error types: every failure a user can fix is one of these, with one line.

Exit codes: a stage (`python -m elastic_context.stages.<stage>`) prints `<stage>: error: <message>`
and exits 1; a CLI command (`elastic-context …`) prints `error: <message>` and exits 2, as
argparse does for a bad argument. Anything else is a bug and ends with a traceback.
"""


class ElasticContextError(Exception):
    """Base of the errors a user can act on; the message is one line naming file/key and problem."""


class ConfigError(ElasticContextError, ValueError):
    """A params key has a wrong type or an out-of-range value."""


class DataError(ElasticContextError, ValueError):
    """An input file or directory is missing, unreadable or holds unusable data."""


class SimulationError(ElasticContextError):
    """A textile became unstable in the simulator; the message names its k."""


class TrackingError(ElasticContextError):
    """The MLflow tracking store cannot be reached or written."""


class ComputeError(ElasticContextError):
    """The configured Dask scheduler cannot be reached, or its workers cannot run this code."""
