"""Exceptions for bad user input. Each carries a one-line message naming the file, the field and what was expected;
the CLI prints it on stderr and exits non-zero, without a traceback."""

__all__ = ["PhongvalError", "SceneError", "InputError"]


class PhongvalError(Exception):
    """Base class of every error phongval reports to a user as one line."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))  # always one line


class SceneError(PhongvalError):
    """A scene file that cannot be loaded or contains something phongval cannot represent."""


class InputError(PhongvalError):
    """A bad argument, parameter file or image given by the user."""
