"""The liptorch error hierarchy.

Every error a user can cause (a bad file, a bad argument) is a :class:`LiptorchError`
subclass whose message is a single line naming the argument or field, what was expected
and what was found.  The CLI prints ``error: <message>`` and exits with status 2.
"""


class LiptorchError(Exception):
    """Base class of every user-facing liptorch error."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))  # always one line


class ConfigError(LiptorchError, ValueError):
    """A setting or argument is out of its allowed range."""


class ContourError(LiptorchError, ValueError):
    """A contour file or contour tensor is malformed."""


class ScanError(LiptorchError, ValueError):
    """A scan (mesh or range image) is unusable."""


class SpeakerFileError(LiptorchError, ValueError):
    """A speaker file is not a liptorch speaker file, or of another version."""


class FrameInputError(LiptorchError, ValueError):
    """A coefficient / ARKit / posture sequence is malformed."""


class RenderError(LiptorchError, RuntimeError):
    """Offscreen rendering or video writing failed."""
