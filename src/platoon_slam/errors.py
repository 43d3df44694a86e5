"""Exceptions raised by the library; the CLI turns them into one-line messages and exit codes."""


class PlatoonSlamError(Exception):
    """Base class of every error the library raises on purpose."""


class ConfigError(PlatoonSlamError, ValueError):
    """A configuration value or file is invalid; the message names the key."""


class WorldError(PlatoonSlamError, ValueError):
    """A world cannot be generated or loaded; the message names the parameter or file."""


class RecordingError(PlatoonSlamError):
    """A recording cannot be written or read; the message names the file or topic."""


class StartPanelMissing(RecordingError):
    """The follower did not see the panel when mapping would start: its start pose is unknown."""
