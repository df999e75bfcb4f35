"""Exceptions raised by granmix.

Every error a user can provoke with a bad parameter or a bad file is a
:class:`GranmixError`. It is a ``ValueError`` so that generic code can catch it,
and the CLI turns it into one line on stderr and exit status 2.
"""

from __future__ import annotations


class GranmixError(ValueError):
    """A user-facing error: a bad parameter, option or input file.

    The message is one line that names the offending parameter or file.
    """


class ParameterError(GranmixError):
    """An invalid model or solver parameter."""


class InputFileError(GranmixError):
    """A malformed or unreadable input file (the message names the file and line)."""
