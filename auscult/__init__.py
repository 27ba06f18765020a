"""The ``auscult`` command line: composes the packages into the user's commands.

The version is :func:`formats.version.software_version` (the distribution is ``auscult-rig``).
"""
