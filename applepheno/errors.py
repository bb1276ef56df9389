"""Errors shared by every part of applepheno."""


class UserError(Exception):
    """A problem with the user's input (a file, an option): printed as one line, never a traceback."""
