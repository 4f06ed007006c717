"""A user's code (a law, its constructor, ``reset()``, its module's ``certify``) under the rule
the twin's own errors follow: whatever it raises, ``SystemExit`` and ``GeneratorExit`` included,
becomes an ordinary exception the run turns into ``status: "error"``; only Ctrl-C
(``KeyboardInterrupt``) stays what it is. A law may not fork: a child process it leaves behind
ends at once (``os._exit``), never writing the run's folder, and the parent's run ends in error.

Also the rule for what ``controller.law`` may name: a function or class written in Python for the
purpose, not a built-in or C function (``builtins:id``) nor a standard-library one.
"""

from __future__ import annotations

import inspect
import os
import sys
from collections.abc import Callable
from typing import Any

from twin.errors import ScenarioError

FORK_EXIT_STATUS = 70
"""The status of a law's forked child, which ends before it can write anything."""

_forks = [0]  # os.fork() calls in this process (register_at_fork, below)


def _count_fork() -> None:
    _forks[0] += 1


os.register_at_fork(after_in_parent=_count_fork)


class UserCodeExit(Exception):  # noqa: N818 (it names what the user's code did)
    """A user's code raised ``SystemExit``, ``GeneratorExit`` or another ``BaseException`` that
    is not ``KeyboardInterrupt``; ``what`` says which, e.g. ``"called sys.exit(7)"``."""

    def __init__(self, what: str, error: BaseException) -> None:
        self.what = what
        self.error = error
        super().__init__(what)


def describe_base(error: BaseException) -> str:
    """``SystemExit(7)`` -> "called sys.exit(7)"; other ``BaseException``s as ``Type: text``."""
    if isinstance(error, SystemExit):
        return f"called sys.exit({error.code!r})"
    text = " ".join(str(error).split())
    return f"raised {type(error).__name__}" + (f": {text}" if text else "")


def call_user(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``; a ``BaseException`` that is neither ``Exception`` nor
    ``KeyboardInterrupt`` comes out as ``UserCodeExit``; a fork inside ``fn`` ends the child at
    once and raises ``UserCodeExit`` in the parent."""
    pid, forks = os.getpid(), _forks[0]
    try:
        out = fn(*args)
    except (Exception, KeyboardInterrupt):
        _end_a_forked_child(pid)
        raise
    except BaseException as error:
        _end_a_forked_child(pid)
        raise UserCodeExit(describe_base(error), error) from None
    _end_a_forked_child(pid)
    if _forks[0] != forks:
        raise UserCodeExit("forked a child process (os.fork): a law may not start processes; "
                           "its child was ended before it could write the run folder",
                           RuntimeError("fork"))
    return out


def _end_a_forked_child(pid: int) -> None:
    if os.getpid() != pid:  # we are the child a law forked: leave without writing anything
        os._exit(FORK_EXIT_STATUS)


def guard_certify(certify: Callable[[Any], Any] | None) -> Callable[[Any], Any] | None:
    """A module's ``certify(scenario)`` under ``call_user``."""
    if certify is None:
        return None

    def guarded(scenario: Any) -> Any:
        return call_user(certify, scenario)

    guarded.__wrapped__ = certify  # type: ignore[attr-defined]
    return guarded


_HEAPTYPE = 1 << 9  # Py_TPFLAGS_HEAPTYPE: a class created by a class statement


def check_law_target(key: str, reference: str, target: Any) -> None:
    """``ScenarioError`` unless ``target`` is a Python function or a class defined in Python, in
    a module outside the standard library."""
    if inspect.isclass(target):
        ok = bool(getattr(target, "__flags__", 0) & _HEAPTYPE)
        kind = "class"
    else:
        ok = inspect.isfunction(target)
        kind = "function"
    if not ok:
        raise ScenarioError(key, reference, f"names a built-in or C {kind} "
                            f"({type(target).__name__}), not a law: give a Python function "
                            "law(m) or a class Law(params, context) written for the purpose")
    module = str(getattr(target, "__module__", "") or "")
    top = module.partition(".")[0]
    if top == "builtins" or top in sys.stdlib_module_names:
        raise ScenarioError(key, reference, f"names a {kind} of the standard library "
                            f"({module}), not a law: give a function law(m) or a class "
                            "Law(params, context) written for the purpose")
