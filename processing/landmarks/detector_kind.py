"""The landmark detectors by name; apart from the detectors so the CLI names them cheaply."""

from enum import StrEnum


class Detector(StrEnum):
    """How landmark candidates are found in a colour image."""

    BLOB = "blob"
    """Default: multi-scale dark blobs (local contrast, roundness, size in mm from depth)."""
    TEMPLATE = "template"
    """The seed paper's method: multi-scale normalised template matching of a dark disc."""
