"""The law interface: any range-based turn-rate law, built in or ``package.module:attribute``.

A law is a plain callable ``law(m) -> float`` or a class ``Law(params, context)`` with ``reset()``
and ``__call__(m)``; ``m`` is a ``Measurement``. It returns the turn rate Omega [rad/s], optionally
with named diagnostic values (``LawResult``). docs/laws.md is the contract; ``record`` holds the
value types, ``reference`` finds a law by name, ``bound`` builds and runs one, ``builtin`` holds
the paper's BLF law and Cao et al.'s baseline written against the same interface.
"""

from twin.law.record import LawContext, LawResult, Measurement

__all__ = ["LawContext", "LawResult", "Measurement"]
