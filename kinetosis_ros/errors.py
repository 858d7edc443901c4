"""Exceptions shared by the core, the command line and the nodes."""


class InputError(ValueError):
    """Bad user input (data, file or argument): the message names the problem.

    The command line turns it into exit code 2 with the message on stderr.
    """


def raised_because_of(exc, exc_type):
    """The first exception of type ``exc_type`` in ``exc``'s chain -- ``exc`` itself, or what
    it was raised from or while handling (``__cause__`` / ``__context__``) -- else None.

    A Ctrl-C can surface as another error: C code that was interrupted reports a failure of
    its own ("ImportError: initialization failed"), and cleanup that fails while the
    interrupt unwinds replaces it with its own error."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, exc_type):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ if exc.__cause__ is not None else exc.__context__
    return None
