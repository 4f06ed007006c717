"""``Summary``: a run's ``summary.json`` as a typed, read-only record with dict access."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Summary(Mapping[str, Any]):
    """What ``summary.json`` holds, with the fields a study reads most typed as attributes.

    ``summary.min_range_m`` and ``summary["min_range_m"]`` are the same value; every other
    field of ``summary.json`` (documented in the README, "What a run writes") is there by key
    and by attribute. Units are in the names: [m], [s], [rad/s], [deg] only in ``_deg`` fields.

    Attributes:
        status: "ok", or "error" for a run that failed (``error`` says why).
        safe: the robot never entered the safety circle r_s (closest approach >= r_s).
        min_range_m: closest approach to the target over the straight segments between ticks [m].
        aux_entries: entries into the auxiliary circle C_a.
        converged_at_s: first time the range and bearing stayed within the summary's
            tolerances [s], or None.
        final_range_m: mean range over the final window [m].
        ticks: controller ticks that ran.
    """

    data: Mapping[str, Any] = field(repr=False)
    status: str = ""
    safe: bool | None = None
    min_range_m: float | None = None
    aux_entries: int | None = None
    converged_at_s: float | None = None
    final_range_m: float | None = None
    ticks: int | None = None

    @classmethod
    def of(cls, data: Mapping[str, Any]) -> Summary:
        """The record of one ``summary.json`` dict (kept whole in ``data``)."""
        g = data.get
        return cls(dict(data), str(g("status", "")), g("safe"), g("min_range_m"),
                   g("aux_entries"), g("converged_at_s"), g("final_range_m"), g("ticks"))

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    def __getattr__(self, name: str) -> Any:
        data = self.__dict__.get("data", {})
        if name in data:
            return data[name]
        raise AttributeError(f"summary has no field {name!r}; it has: {', '.join(data)}")

    def to_dict(self) -> dict[str, Any]:
        """A plain dict, as ``summary.json`` holds it."""
        return dict(self.data)
