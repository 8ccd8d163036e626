"""The project's small exception family and its process exit codes."""

__all__ = [
    "FrameError",
    "ConfigError",
    "DeviceError",
    "PipeError",
    "SetpointRefused",
    "EXIT_OK",
    "EXIT_FAILURE",
    "EXIT_CONFIG",
]

#: clean stop
EXIT_OK = 0
#: a run-time failure; the supervisor restarts the process (with backoff)
EXIT_FAILURE = 1
#: bad configuration or bad command line: the supervisor must NOT restart (sysexits EX_CONFIG)
EXIT_CONFIG = 78


class FrameError(ValueError):
    """A frame on a pipe is malformed, ill-typed or out of range."""


class ConfigError(ValueError):
    """Configuration (file or command line) is invalid; names the key, expected and found."""


class DeviceError(RuntimeError):
    """A device, binding or backend is missing or failed."""


class PipeError(RuntimeError):
    """A pipe path is unsafe or unusable (symlink, not a FIFO, foreign owner, other-writable)."""


class SetpointRefused(ValueError):
    """A set-point is outside the allowed range or moves more than the largest step.

    The message names the limit and the found value; ``limit`` says which one (``range``,
    ``step``, ``finite``, or ``unknown``: no current set-point to move from yet) and
    ``value_mm`` is the refused set-point, mm (NaN where there is none).
    """

    def __init__(self, message: str, *, limit: str, value_mm: float) -> None:
        super().__init__(message)
        self.limit = limit
        self.value_mm = value_mm
