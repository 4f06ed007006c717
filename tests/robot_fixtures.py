"""Shared by the robot-server tests: a stand-in for the wheels a robot server drives."""

from __future__ import annotations


class Wheels:
    """Records every set-point (left, right) [speed units]; reads back the last one."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, int]] = []

    def set(self, left: int, right: int) -> None:
        self.calls.append((left, right))

    def read(self) -> tuple[int, int]:
        return self.calls[-1] if self.calls else (0, 0)
