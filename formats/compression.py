"""The chunk compression of a session file, apart from the writer so the CLI can name it cheaply."""

from enum import StrEnum


class Compression(StrEnum):
    """Chunk compression. lz4 is the default: zstd does not keep up with 30 fps on 2 cores."""

    LZ4 = "lz4"
    ZSTD = "zstd"
    NONE = "none"
