"""What ``auscult export`` writes; apart from :mod:`formats.export` so the CLI names it cheaply."""

from enum import StrEnum


class ExportKind(StrEnum):
    """What ``export_session`` writes."""

    PARQUET = "parquet"
    PNG = "png"
    WAV = "wav"
