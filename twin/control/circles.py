"""The three circles of the paper and its Assumption 1 on their radii."""

from __future__ import annotations

from dataclasses import dataclass

from twin.errors import AssumptionError


@dataclass(frozen=True)
class Condition:
    """One checked inequality: its text, whether it holds, and the numbers on each side."""

    name: str
    text: str
    holds: bool
    lhs: float
    rhs: float


@dataclass(frozen=True)
class Circles:
    """Radii of the desired (r_d), auxiliary (r_a) and safety (r_s) circles [m], centred on H."""

    desired_m: float
    auxiliary_m: float
    safety_m: float

    def assumption_1(self) -> tuple[Condition, Condition, Condition]:
        """The paper's Assumption 1, each condition separately.

        (i) r_d > r_a > r_s, (ii) r_d < r_s + r_a, (iii) r_a^2 > r_d r_s.
        """
        r_d, r_a, r_s = self.desired_m, self.auxiliary_m, self.safety_m
        return (
            Condition("i", "r_d > r_a > r_s", r_d > r_a > r_s, r_d - r_a, r_a - r_s),
            Condition("ii", "r_d < r_s + r_a", r_d < r_s + r_a, r_d, r_s + r_a),
            Condition("iii", "r_a^2 > r_d r_s", r_a**2 > r_d * r_s, r_a**2, r_d * r_s),
        )

    def satisfies_assumption_1(self) -> bool:
        return all(c.holds for c in self.assumption_1())

    def require_assumption_1(self) -> None:
        """Raise ``AssumptionError`` naming the first condition of Assumption 1 that fails."""
        values = {"r_d": self.desired_m, "r_a": self.auxiliary_m, "r_s": self.safety_m}
        for condition in self.assumption_1():
            if not condition.holds:
                raise AssumptionError(f"({condition.name}) {condition.text}", values)
