"""Errors of the `orient` layer that the CLI maps to exit statuses."""


class InputError(Exception):
    """Bad usage or bad input (exit status 2); the message names what was wrong and where."""
