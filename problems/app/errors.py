"""The application's user errors: printed as one line naming the fix, exit status 2."""


class BadInput(Exception):
    """A user error: printed as one line, exit 2."""
