"""The one exception type the CLI turns into a one-line message and exit status 2."""


class LadybotError(Exception):
    """Bad input or a state the user can fix: missing file, wrong shape, mismatched run, ..."""
