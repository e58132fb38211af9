"""elastic-context: the Elastic Context (EC) of textiles and models conditioned on it."""

__version__ = "0.1.0"
