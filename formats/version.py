"""The software version written into every document and printed by ``auscult --version``.

Read from the installed distribution's metadata, here below every package so the CLI, the
benchmarks and the libraries report one number. The distribution is ``auscult-rig`` (the name
``auscult`` on the package index belongs to another project); the import packages and the
command keep the name ``auscult``.
"""

from importlib.metadata import PackageNotFoundError, version

DISTRIBUTION = "auscult-rig"
"""The name ``pip install`` knows this project by."""

try:
    SOFTWARE_VERSION = version(DISTRIBUTION)
except PackageNotFoundError:  # running from a source tree that was never installed
    SOFTWARE_VERSION = "0.0.0+unknown"
