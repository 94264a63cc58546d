"""Error types shared by the core library.

Every error raised for bad *input* derives from :class:`ArmatureError`; its ``str()`` is
one line that says what is wrong and where (file, line or frame). The CLI prints it as is
and exits non-zero; the HTTP service maps it to an RFC 9457 problem (422/415/413).
"""


class ArmatureError(Exception):
    """Bad input or an impossible request; the message is one user-facing line."""


class InputFormatError(ArmatureError):
    """A file is not in the format it claims, or is malformed (message names the line)."""


class UnsupportedFormatError(ArmatureError):
    """The file type is not one we read (message lists the supported ones)."""


class LimitExceededError(ArmatureError):
    """The input is larger than a configured limit (vertices, faces, frames, bytes)."""


class NotHumanError(ArmatureError):
    """A mesh or skeleton does not look like a human body (message says what was found)."""


class UnusableSkeletonError(ArmatureError):
    """The skeleton's readings contradict each other beyond repair (verdict ``unusable``):
    the message says which markers would settle it. ``quality``: the verdict as a dict
    (``verdict``, ``reason``, ``markers``, ``signals``); ``report``: the skeleton report
    of the attempt (JSON-ready), or None."""

    def __init__(self, message: str, *, quality: dict | None = None,
                 report: dict | None = None):
        super().__init__(message)
        self.quality = quality or {}
        self.report = report
