"""The one user-facing error type: the CLI prints its message on one line and exits with code 2."""


class InputError(Exception):
    """Bad user input (file, frame, channel or field named in the message)."""
