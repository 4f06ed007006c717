"""Simulated 3D markers: a tracking cap on the Khepera IV (and a post on the target).

Each rigid body carries a marker set, offsets o_j in the body frame [mm]. In frame k the labelled
marker j of a body with position p [mm] and rotation R (column-major m, R[i][c] = m[3c + i]) is

    x_j = p + R o_j + e_j,   e_j ~ N(0, sigma^2 I)   [mm]

with its own noise sigma (``noise_m``) and its own occlusion: a marker is lost when its body is
occluded (the 6D frame is NaN) or, independently, with probability ``occlusion_p`` per frame. Its
residual is |e_j| [mm]; a body's residual (6DRes, 6DEulerRes) is the RMS of the residuals of its
visible markers (NaN when none is visible). The random numbers of frame k depend on (seed, k)
alone - they are row k % 256 of a block drawn from a generator seeded with (seed, k // 256), so
the server's loop builds a generator once per 256 frames - and the same seed gives the same
markers whichever client asks.

The cap: the Khepera IV is 140 mm across and 58 mm high (models/khepera4/README.md); the body
origin is the top-centre of the shell. K-Team ships no cap, so the layout is a typical one: four
12 mm markers on posts inside the 70 mm radius, none two at the same distance from the centre,
so that QTM's rigid body identification is unambiguous and the front marker marks the heading
(+x of the body).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from twin.qtm.protocol import Body6D

Vec3 = tuple[float, float, float]

KHEPERA_CAP_MM: tuple[Vec3, ...] = (
    (50.0, 0.0, 20.0),     # front, on the heading
    (-30.0, 40.0, 20.0),   # rear left
    (-35.0, -25.0, 20.0),  # rear right
    (5.0, 15.0, 35.0),     # high centre post
)
"""Marker offsets of the Khepera IV tracking cap in the body frame [mm]."""

BLOCK = 256
"""Frames whose marker noise is drawn together (see the module docstring)."""

TARGET_POST_MM: tuple[Vec3, ...] = ((0.0, 0.0, 300.0), (40.0, 0.0, 250.0), (0.0, 30.0, 200.0))
"""Marker offsets of the target's post in its body frame [mm] (origin on the floor)."""


@dataclass(frozen=True)
class MarkerSet:
    """The markers of one rigid body: its name and the offsets in its frame [mm]."""

    body: str
    offsets_mm: tuple[Vec3, ...]

    @property
    def labels(self) -> tuple[str, ...]:
        """QTM's default labels for a body's points: ``"<body> - 1"``, ``"<body> - 2"``, ..."""
        return tuple(f"{self.body} - {i + 1}" for i in range(len(self.offsets_mm)))


@dataclass(frozen=True)
class MarkerNoise:
    """Per-marker noise sigma [m], per-frame occlusion probability [-] and the seed."""

    noise_m: float = 0.0002
    occlusion_p: float = 0.01
    seed: int = 0


@dataclass(frozen=True)
class MarkerFrame:
    """Markers of one frame, in label order.

    positions_mm: (x, y, z) per marker [mm], NaN when occluded.
    residuals_mm: per marker [mm], NaN when occluded.
    body_residuals_mm: per rigid body [mm], NaN when the body or all its markers are lost.
    """

    positions_mm: tuple[Vec3, ...]
    residuals_mm: tuple[float, ...]
    body_residuals_mm: tuple[float, ...]

    @property
    def visible(self) -> tuple[int, ...]:
        """Indices of the markers seen this frame."""
        return tuple(i for i, r in enumerate(self.residuals_mm) if not math.isnan(r))


def marker_sets_for(body_names: tuple[str, ...]) -> tuple[MarkerSet, ...]:
    """The robot (first body) wears the cap; any further body (the target) a post."""
    return tuple(MarkerSet(name, KHEPERA_CAP_MM if i == 0 else TARGET_POST_MM)
                 for i, name in enumerate(body_names))


class MarkerModel:
    """Markers of every body from a frame's 6D bodies (one marker set per body, in body order)."""

    def __init__(self, sets: tuple[MarkerSet, ...], noise: MarkerNoise | None = None) -> None:
        self.sets = sets
        self.noise = noise or MarkerNoise()
        self.labels = tuple(label for s in sets for label in s.labels)

    def measure(self, sequence: int, bodies: tuple[Body6D, ...]) -> MarkerFrame:
        """Markers for the ``sequence``-th frame the server publishes (its seed)."""
        total = len(self.labels)
        normals, uniforms = _draws(int(self.noise.seed) & 0xFFFFFFFF, total,
                                   int(sequence) // BLOCK)
        scale = self.noise.noise_m * 1000.0
        errors = [[scale * v for v in row] for row in normals[int(sequence) % BLOCK]]
        lost = [u < self.noise.occlusion_p for u in uniforms[int(sequence) % BLOCK]]
        positions: list[Vec3] = []
        residuals: list[float] = []
        body_residuals: list[float] = []
        index = 0
        for marker_set, body in zip(self.sets, bodies, strict=True):
            seen: list[float] = []
            for offset in marker_set.offsets_mm:
                if body.occluded or lost[index]:
                    positions.append((math.nan,) * 3)
                    residuals.append(math.nan)
                else:
                    error = errors[index]
                    positions.append(_place(body, offset, error))
                    residuals.append(math.sqrt(error[0] ** 2 + error[1] ** 2 + error[2] ** 2))
                    seen.append(residuals[-1])
                index += 1
            body_residuals.append(math.sqrt(sum(r * r for r in seen) / len(seen)) if seen
                                  else math.nan)
        return MarkerFrame(tuple(positions), tuple(residuals), tuple(body_residuals))


@lru_cache(maxsize=4)
def _draws(seed: int, total: int, block: int) -> tuple[list, list]:
    """Standard normals (BLOCK, total, 3) and uniforms (BLOCK, total) of one block of frames."""
    rng = np.random.default_rng((seed, 0x3D, block))
    return rng.standard_normal((BLOCK, total, 3)).tolist(), rng.random((BLOCK, total)).tolist()


def _place(body: Body6D, offset: Vec3, error: list[float]) -> Vec3:
    m, p = body.rotation, body.position_mm
    return tuple(float(p[i] + m[i] * offset[0] + m[3 + i] * offset[1] + m[6 + i] * offset[2]
                       + error[i]) for i in range(3))
