"""One exception hierarchy for throwopt.

Every error says what to fix: the quantity, the index, the value, the bound and the unit.
Bad *input* raises one of these; an infeasible or late plan is a status, not an exception
(see :class:`throwopt.planner.PlanStatus`).
"""

from __future__ import annotations


class ThrowoptError(Exception):
    """Base class of every error raised on purpose by throwopt."""


class ModelError(ThrowoptError):
    """The robot description cannot be used (missing file, frame, unsupported joint...)."""


class StateError(ThrowoptError, ValueError):
    """A joint-space state has the wrong length, is not finite, or breaks a limit."""


class RecordingError(ThrowoptError, ValueError):
    """A mocap recording is corrupt (wrong header, text in a number field, time going back)."""

    def __init__(self, message: str, *, line: int | None = None, path: str | None = None):
        where = ""
        if path is not None:
            where += f"{path}"
        if line is not None:
            where += f":{line}" if where else f"line {line}"
        super().__init__(f"{where}: {message}" if where else message)
        self.line = line
        self.path = path


class RequestError(ThrowoptError, ValueError):
    """A plan request (or a wire payload) is malformed or out of range."""


class CodecError(ThrowoptError, ValueError):
    """A CAN payload cannot be encoded or decoded."""


class MotorError(ThrowoptError):
    """A motor did not answer, answered from an unexpected id, or reported an error code."""

    def __init__(self, message: str, *, motor_id: int | None = None, error_code: int | None = None):
        super().__init__(message)
        self.motor_id = motor_id
        self.error_code = error_code


class ConfigError(ThrowoptError, ValueError):
    """A configuration value is missing or out of range."""


class SimulationError(ThrowoptError, ValueError):
    """A simulator input is invalid (bad command, joint index, duration...)."""
