"""The one error type the command line turns into a clear sentence and exit 2."""


class UserError(Exception):
    """Bad input: the message says what is wrong, where, and how to fix it."""
