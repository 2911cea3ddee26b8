"""The exceptions the CLI turns into a one-line message and exit status 2."""


class LadybotError(Exception):
    """Bad input or a state the user can fix: missing file, wrong shape, mismatched run, ..."""


class UserCodeError(LadybotError):
    """Code the user passed in (``--policy``) raised: one line naming that code and the exception
    (``ladybot --debug`` shows its traceback, kept as ``__cause__``). A ``SystemExit`` raised by
    user code is one of these too: it must not end a command as if it had finished."""


def user_code_error(what: str, exc: BaseException) -> UserCodeError:
    """The one-line error for ``exc`` raised by user code ``what`` (e.g. ``policy 'pkg.mod:make'``)."""
    if isinstance(exc, SystemExit):
        return UserCodeError(f"{what} called exit ({exc.code!r}) instead of returning; nothing was finished")
    text = str(exc).strip()
    first = text.splitlines()[0] if text else ""
    return UserCodeError(f"{what} raised {type(exc).__name__}" + (f": {first}" if first else ""))
