"""A user's ``--policy``, guarded: whatever its module, factory or policy raises is one line.

:func:`load_factory` imports ``package.module:make_policy`` (:func:`ladybot.envs.policy.load_policy_factory`),
:func:`build` calls the factory and :class:`UserPolicy` wraps the policy it returns. An exception
raised by the user's code -- ``SystemExit`` included, even ``SystemExit(0)``, so a policy cannot
end ``ladybot grasp`` with exit 0 before its table is printed -- becomes a
:class:`~ladybot.errors.UserCodeError` that names the policy and the exception, with the original
kept as its cause (``ladybot --debug`` prints its traceback). A Ctrl-C (``KeyboardInterrupt``)
is let through: it ends the command with exit 130. Our own one-line errors pass unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ladybot.errors import LadybotError, user_code_error

PASS_THROUGH = (KeyboardInterrupt, LadybotError)
"""Not the user's fault to be wrapped: a Ctrl-C, and errors that are already one line."""


def load_factory(spec: str) -> Callable[..., Any]:
    """The factory ``spec`` names; a module that raises while it is imported is a UserCodeError."""
    from ladybot.envs.policy import load_policy_factory

    try:
        return load_policy_factory(spec)
    except PASS_THROUGH:
        raise
    except BaseException as exc:  # the user's module itself failed (a SyntaxError, an exit at import)
        raise user_code_error(f"policy {spec!r} (importing its module)", exc) from exc


def build(make: Callable[[], Any], spec: str) -> UserPolicy:
    """``make()`` (the call of the user's factory), its policy guarded; a factory that raises is a
    UserCodeError naming ``spec``."""
    try:
        policy = make()
    except PASS_THROUGH:
        raise
    except BaseException as exc:
        raise user_code_error(f"policy {spec!r} (its factory)", exc) from exc
    return policy if isinstance(policy, UserPolicy) else UserPolicy(policy, spec)


class UserPolicy:
    """A user's policy whose call and ``reset()`` raise only UserCodeErrors (or a Ctrl-C). Other
    attributes are the policy's own."""

    def __init__(self, policy: Callable[[dict], dict], spec: str) -> None:
        self.policy, self.spec = policy, spec

    def _guarded(self, what: str, fn: Callable, *args: Any) -> Any:
        try:
            return fn(*args)
        except PASS_THROUGH:
            raise
        except BaseException as exc:
            raise user_code_error(f"policy {self.spec!r} ({what})", exc) from exc

    def __call__(self, obs: dict) -> dict:
        return self._guarded("its call", self.policy, obs)

    def reset(self) -> None:
        if hasattr(self.policy, "reset"):
            self._guarded("reset()", self.policy.reset)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["policy"], name)
