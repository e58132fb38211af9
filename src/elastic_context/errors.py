"""The project's own error types: every failure a user can fix is one of these, with one line."""


class ElasticContextError(Exception):
    """Base of the errors a user can act on; the message is one line naming file/key and problem."""


class ConfigError(ElasticContextError, ValueError):
    """A params key has a wrong type or an out-of-range value."""


class DataError(ElasticContextError, ValueError):
    """An input file or directory is missing, unreadable or holds unusable data."""
