"""The law interface: any range-based turn-rate law, built in or ``package.module:attribute``.

A law is a plain callable ``law(m) -> float`` or a class ``Law(params, context)`` with ``reset()``
and ``__call__(m)``; ``m`` is a ``Measurement``. It returns the turn rate Omega [rad/s], optionally
with named diagnostic values (``LawResult``). docs/laws.md is the contract; ``record`` holds the
value types, ``reference`` finds a law by name, ``bound`` builds and runs one, ``builtin`` holds
the paper's BLF law and Cao et al.'s baseline written against the same interface, ``binding``
gives a scenario's law, its params and its trace columns.
"""

from twin.law.binding import bind_law, law_columns, law_context, law_params, law_summary
from twin.law.bound import BoundLaw, build_law
from twin.law.builtin import BUILTIN_LAWS, BLFLaw, CaoLaw
from twin.law.record import NO_DIAGNOSTICS, LawContext, LawResult, Measurement, Neighbour
from twin.law.reference import LawSpec, resolve_law

__all__ = [
    "BUILTIN_LAWS", "NO_DIAGNOSTICS", "BLFLaw", "BoundLaw", "CaoLaw", "LawContext", "LawResult",
    "LawSpec", "Measurement", "Neighbour", "bind_law", "build_law", "law_columns", "law_context",
    "law_params", "law_summary", "resolve_law",
]
