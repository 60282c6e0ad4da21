"""One exception hierarchy: the CLI turns a SmarlaError into one clear line and exit 1."""


class SmarlaError(Exception):
    """Base of every error the project raises on purpose (bad input, bad files, misuse)."""


class LogFormatError(SmarlaError):
    """A file is not a smarla log, or is too damaged to yield anything."""


class CorpusError(SmarlaError):
    """A set of logs cannot form one corpus (empty, mixed cases or agents, duplicate episodes)."""


class RecordingError(SmarlaError):
    """Recording cannot start or continue (unknown case, mismatched agent, unwritable output)."""


class MonitorError(SmarlaError):
    """A monitor file is invalid, tampered with, or does not fit the logs it is applied to."""
