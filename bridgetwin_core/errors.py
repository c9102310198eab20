"""User-facing errors.

Every mistake a user can make (a bad path, a broken file, implausible units, ...) is raised as a
:class:`BridgeTwinError`.  The command line prints ``str(err)`` and exits with ``err.exit_code``; the
Blender add-on passes the same text to ``Operator.report``.  Anything else that escapes is a bug.
"""

from __future__ import annotations


class BridgeTwinError(Exception):
    """An error the user can fix: says what is wrong, where, and what to do.

    ``where`` is a file (optionally with a line or field), ``hint`` what to do about it.
    """

    exit_code = 2

    def __init__(self, message: str, *, where: str | None = None, hint: str | None = None):
        self.message = message
        self.where = where
        self.hint = hint
        super().__init__(self.__str__())

    def __str__(self) -> str:
        text = f"{self.where}: {self.message}" if self.where else self.message
        if self.hint:
            text += f" ({self.hint})"
        return text


class InputError(BridgeTwinError):
    """The input files or folders cannot be read as labelled clusters."""


class FitError(BridgeTwinError):
    """A cluster cannot be fitted (too few points, degenerate, ...)."""


class Cancelled(BridgeTwinError):
    """The user cancelled a long-running job (raised from a progress callback)."""

    exit_code = 130

    def __init__(self, message: str = "cancelled by the user"):
        super().__init__(message)


class Terminated(KeyboardInterrupt):
    """The process was asked to stop (SIGTERM, e.g. by a fleet scheduler or ``kill``).

    Raised from the signal handler the command line installs, so it unwinds like Ctrl-C: every
    ``finally`` runs and removes the temporary files of unfinished outputs.  A KeyboardInterrupt,
    not an Exception, so that no ``except Exception`` on the way turns it into a file error.
    """

    exit_code = 143
