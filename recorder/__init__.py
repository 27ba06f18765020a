"""Capture on the rig: the scan routine, streams on one clock, encoding into a session file.

Entry point::

    from recorder import RecordOptions, record_session

    path = record_session(rig_config, RecordOptions(subject_id="S012"), on_status=print)
    # sessions/S012-20260101-100000/session.mcap

``docs/recording.md`` describes the routine, the clocks, the pipeline, health and failure
handling; the modules hold the details.
"""

from formats.session_folder import SESSION_FILE
from recorder.errors import PreflightError, RecorderError, ScanError
from recorder.health import RecordStatus, StatusCallback, StreamStatus
from recorder.options import Device, LossPolicy, RecordOptions
from recorder.session import record_session

__all__ = [
    "SESSION_FILE",
    "Device",
    "LossPolicy",
    "PreflightError",
    "RecordOptions",
    "RecordStatus",
    "RecorderError",
    "ScanError",
    "StatusCallback",
    "StreamStatus",
    "record_session",
]
