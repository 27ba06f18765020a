"""Error types. ``AuscultError`` is the root of every error the CLI reports as ``error: ...``.

It lives in ``formats`` because that package is imported by every other one; each area adds its
own subclass (``DeviceError`` in ``rig``, ``ProcessingError`` in ``processing``, ...). Messages say
what happened, the offending value, and what to do next.
"""


class AuscultError(Exception):
    """Root of all errors that the command line reports without a traceback."""


class ConfigError(AuscultError):
    """A configuration value is missing, misspelt or outside its allowed range (rig, sim)."""


class FormatError(AuscultError):
    """A session file (or a file offered as one) is malformed, incomplete or unsupported."""


class SessionExistsError(FormatError):
    """Refusing to write over an existing session file."""


class UnsupportedVersionError(FormatError):
    """The file was written by a newer major format version than this reader understands."""


class MissingDataError(FormatError):
    """A topic, metadata record or time range that the caller needs is absent from the file."""
