"""User-facing errors: printed as one line by the CLI, never as a traceback."""


class UserError(ValueError):
    """Bad input (a file, field or value); the message names it and says what to do."""


class RunFailed(RuntimeError):
    """Training failed; the run record says so (status failed, step, error)."""
