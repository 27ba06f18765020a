"""Errors raised by the rig's drivers, kinematics and configuration.

Every one subclasses ``formats.errors.AuscultError`` so the CLI reports it as one ``error:`` line.
Drivers translate SDK and socket exceptions into these at their boundary (``raise ... from err``)
so that callers (recorder, replay) handle one family of errors whatever the device.
"""

from formats.errors import AuscultError, ConfigError

__all__ = [  # ConfigError lives in formats, beside the config toolkit every area shares
    "ConfigError",
    "DeviceConnectionError",
    "DeviceError",
    "DeviceTimeoutError",
    "JointLimitError",
    "KinematicsError",
    "MissingSdkError",
    "MotionError",
    "SingularityError",
    "UnreachablePoseError",
]


class DeviceError(AuscultError):
    """A device did not do what was asked, or reported a fault."""


class DeviceConnectionError(DeviceError):
    """A device cannot be reached, or the connection to it was lost."""


class DeviceTimeoutError(DeviceError):
    """A device did not answer or finish within the allowed time."""


class MissingSdkError(DeviceError):
    """A device's SDK (Python package or native runtime) is not installed."""


class MotionError(DeviceError):
    """The robot refused, aborted or failed a motion (protective stop, program stopped, ...)."""


class KinematicsError(AuscultError):
    """A kinematic computation has no valid answer for its input."""


class UnreachablePoseError(KinematicsError):
    """No joint configuration places the flange at the requested pose."""


class SingularityError(KinematicsError):
    """The requested pose lies on (or too close to) a kinematic singularity."""


class JointLimitError(KinematicsError):
    """Every solution for the requested pose violates a joint limit."""
