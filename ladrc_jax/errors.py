"""The error type of bad input, distinct from bugs.

Every check of a value given by the user (a parameter, a file, a command-line argument)
raises ``InputError``: a ``ValueError`` whose one-line message names the field, the value and
what is allowed. The command line reports it in one line with exit status 2; any other
exception is a bug and keeps its traceback (exit status 1).
"""

from __future__ import annotations


class InputError(ValueError):
    """A value given by the user is not allowed; the message names the field and the range."""


class InputTypeError(InputError, TypeError):
    """A value given by the user has the wrong type (also a ``TypeError``)."""
