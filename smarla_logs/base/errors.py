"""One exception hierarchy: the CLI turns a SmarlaError into one clear line and exit 1."""


class SmarlaError(Exception):
    """Base of every error the project raises on purpose (bad input, bad files, misuse)."""


class LogFormatError(SmarlaError):
    """A file is not a smarla log, or is too damaged to yield anything."""


class CorpusError(SmarlaError):
    """A set of logs cannot form one corpus (empty, mixed cases or agents, duplicate episodes)."""


class RecordingError(SmarlaError):
    """Recording cannot start or continue (unknown case, mismatched agent, bad start states);
    its output folder or files not writable is an OutputError, as every command's."""


class MonitorError(SmarlaError):
    """A monitor file is invalid, tampered with, or does not fit the logs it is applied to."""


class SettingsError(SmarlaError):
    """A fit's, search's or replay's settings are invalid or do not go together (a settings
    record refusing a value, a setting of one model given to another). `setting` names the
    setting at fault (the API's name, e.g. "trees") where one does; `reason` is the message
    without it, for a caller that names the setting its own way (the CLI's --trees)."""

    def __init__(self, message: str, *, setting: str | None = None, reason: str | None = None):
        super().__init__(message)
        self.setting = setting
        self.reason = reason or message


class OutputError(SmarlaError):
    """An output (a monitor file, a results folder, a recording's or an export's files) cannot
    be written where it was asked for: not a folder, already there, locked by another run,
    or the write itself failed."""


class WriteError(OutputError, OSError):
    """A write the machine refused (a full disk, a read-only folder), its message naming the
    user's output; still the OSError it was (errno, strerror), for callers that catch those."""

    def __init__(self, message: str, cause: OSError | None = None):
        super().__init__(message)
        self.message = message
        if cause is not None:
            self.errno, self.strerror = cause.errno, cause.strerror

    def __str__(self) -> str:  # the message, not OSError's "[Errno 28] ..."
        return self.message
