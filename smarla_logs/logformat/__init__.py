"""The one owner of the smarla MCAP log format (v1): schemas, writer, reader, recovery."""

from .metadata import RecordingMetadata
from .reader import EpisodeColumns, FileReport, LostEpisode, read_log
from .schema import FORMAT_VERSION
from .writer import LogWriter, WholeEpisode

__all__ = [
    "FORMAT_VERSION",
    "EpisodeColumns",
    "FileReport",
    "LogWriter",
    "LostEpisode",
    "RecordingMetadata",
    "WholeEpisode",
    "read_log",
]
