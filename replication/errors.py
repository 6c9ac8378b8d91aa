"""Errors that reach the user as one clear message, never as a traceback."""


class ReplicationError(Exception):
    """Base class: the CLI prints ``error: <message>`` and exits with status 2."""


class DataError(ReplicationError):
    """A data set, a file in it, or its layout is unusable."""


class ConfigError(ReplicationError):
    """A configuration value or override is invalid."""


class ModelError(ReplicationError):
    """A saved model is missing, unreadable or does not match the features."""
