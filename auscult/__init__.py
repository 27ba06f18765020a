"""The ``auscult`` command line: composes the packages into the user's commands."""

from formats.version import SOFTWARE_VERSION

__version__ = SOFTWARE_VERSION
