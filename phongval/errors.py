"""Exceptions for bad user input. Each carries a one-line message naming the file, the field and what was expected;
the CLI prints it on stderr and exits non-zero, without a traceback."""

__all__ = ["PhongvalError", "SceneError", "InputError", "OutputError"]


class PhongvalError(Exception):
    """Base class of every error phongval reports to a user as one line."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))  # always one line


class SceneError(PhongvalError):
    """A scene file that cannot be loaded or contains something phongval cannot represent."""


class InputError(PhongvalError):
    """A bad argument, parameter file or image given by the user."""


class OutputError(PhongvalError):
    """An output that could not be written (an unwritable folder, a full disk): nothing was published."""

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}; nothing was written")

    @classmethod
    def from_os(cls, path: str, exc: OSError) -> "OutputError":
        text = exc.strerror or str(exc)
        return cls(path, text[:1].lower() + text[1:])
