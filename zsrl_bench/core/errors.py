"""User-facing errors: printed as one line by the CLI, never as a traceback."""


class UserError(ValueError):
    """Bad input (a file, field or value); the message names it and says what to do."""


class RunFailed(RuntimeError):
    """Training failed; the run record says so (status failed, step, error)."""


def first_line(err: BaseException) -> str:
    """The first line of an exception's message (its type's name when it has none): some
    errors, torch's C++ ones among them, carry a whole stack."""
    return (str(err).splitlines() or [type(err).__name__])[0]
