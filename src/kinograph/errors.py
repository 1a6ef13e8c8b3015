"""The one exception type the CLI turns into a one-line message and a non-zero exit."""


class KinographError(Exception):
    """Bad input or an impossible job. ``str(err)`` is the whole user-facing line.

    Raise it with the file (and line, where known) first: ``f"{path}:{line}: problem"``.
    """


class InputError(KinographError):
    """A file or argument the user gave us is malformed."""


class NoPartsError(KinographError):
    """The demonstration was read, but nothing in it moves rigidly: there is no part to learn."""
