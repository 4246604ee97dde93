"""The project's exception hierarchy.

Every error a user can cause (a bad file, a bad argument) is raised as a subclass of
:class:`ScrewgraphError`, with a message that says what was wrong and, where it applies, where
(file and line). The CLI turns these into one line on stderr and exit code 2.
"""

from __future__ import annotations


class ScrewgraphError(Exception):
    """Base class of every error screwgraph raises on purpose."""


class InputError(ScrewgraphError, ValueError):
    """Bad input data: a malformed file, non-finite numbers, too few poses, no motion.

    Attributes:
        source: the file (or other source name) the data came from, if known.
        line: the 1-based line number in that file, if the problem is on one line.
    """

    def __init__(self, message: str, source: str | None = None, line: int | None = None):
        self.source = source
        self.line = line
        self.reason = message
        where = ""
        if source is not None:
            where = f"{source}:{line}: " if line is not None else f"{source}: "
        super().__init__(where + message)


class EstimationError(ScrewgraphError, RuntimeError):
    """The estimator could not produce an estimate (e.g. the graph is under-determined)."""
