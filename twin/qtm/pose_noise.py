"""Noise on all six axes of the 6D poses the stand-in streams, before the scenario clock too.

The scenario's MoCap model (``robot.mocap``) is planar: it draws x, y [m] and yaw [rad] noise for
the controller, and every offline number depends on those draws alone. QTM measures six axes, so
the stand-in adds, per published frame n, from a generator seeded with (scenario seed, n) only
(the plant's streams are untouched, so offline numbers do not change):

    z     = z_0 + e_z,              e_z ~ N(0, z_noise_m^2)            [m]
    roll  = e_r, pitch = e_p,       e_r, e_p ~ N(0, tilt_noise_rad^2)  [rad]

and, for the frames before the scenario's clock starts (the robot at rest at its initial pose,
where the plant draws nothing), the planar part too:

    x = x_0 + e_x, y = y_0 + e_y    e_x, e_y ~ N(0, position_noise_m^2)  [m]
    yaw = yaw_0 + e_yaw             e_yaw ~ N(0, yaw_noise_rad^2)       [rad]

The rotation is QTM's default Euler convention, R = Rx(roll) Ry(pitch) Rz(yaw), sent column-major,
so the 6DEuler component gives back exactly (roll, pitch, yaw) and a static robot's frames have
standard deviations equal to the configured noise on every axis.

Defaults (scenario keys ``mocap.z_noise_m`` = 0.0003 m, ``mocap.tilt_noise_deg`` = 0.2 deg), from
shared/facts/khepera4.md "MoCap and loop rates seen in practice": static MoCap position noise is
sub-millimetre (Vicon < 0.025 mm, OptiTrack < 0.06 mm) and no public angle-noise figure exists;
z takes the planar default (0.3 mm, conservative against those figures); the tilt is derived from
the 3D marker model (0.2 mm per marker, ``markers``) over the cap's lever arms: the markers' rms
distance from the centroid across the roll and pitch axes is 47 mm and 68 mm, so a least-squares
plane fit has sigma = 0.2 / 47 ... 0.2 / 68 rad = 0.17 ... 0.24 deg; 0.2 deg is taken.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from twin.qtm.protocol import Body6D, pose_to_body6d
from twin.scenario.target_motion import TargetPath
from twin.units import MM_PER_M

NOISE_STREAM = 0x6D
"""Third seed word of the 6D pose noise (the 3D markers use 0x3D)."""
BLOCK = 1024
"""Frames whose unit normals are drawn together: frame n's are row n % BLOCK of the block
seeded with (seed, NOISE_STREAM, n // BLOCK), so they depend on (seed, n) alone and cost a
generator only once per BLOCK frames (a generator per frame took 70 us on the server's loop)."""
TARGET_NOISE_STREAM = 0x7D
"""Third seed word of the target body's pose noise: independent of the robot's."""


@dataclass(frozen=True)
class PoseNoise:
    """Standard deviations of the 6D pose noise and the seed.

    position_m: x and y [m]; yaw_rad: heading [rad]; z_m: height [m]; tilt_rad: roll and pitch
    [rad]; seed: the scenario's seed; stream: third seed word (``NOISE_STREAM`` for the robot,
    ``TARGET_NOISE_STREAM`` for the target's body).
    """

    position_m: float = 0.0003
    yaw_rad: float = math.radians(0.1)
    z_m: float = 0.0003
    tilt_rad: float = math.radians(0.2)
    seed: int = 0
    stream: int = NOISE_STREAM


def rotation_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """R = Rx(roll) Ry(pitch) Rz(yaw) column-major (m[3 c + r] = R[r][c]); angles [rad]."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    r = ((cp * cy, -cp * sy, sp),
         (cr * sy + sr * sp * cy, cr * cy - sr * sp * sy, -sr * cp),
         (sr * sy - cr * sp * cy, sr * cy + cr * sp * sy, cr * cp))
    return tuple(r[row][col] for col in range(3) for row in range(3))


def noisy_body(x_m: float, y_m: float, z_m: float, yaw_rad: float, noise: PoseNoise,
               frame: int, planar: bool) -> Body6D:
    """The 6D body of frame ``frame`` at the pose (x, y, z [m], yaw [rad]) with its noise.

    planar: also add the x, y, yaw noise (True before the clock starts; after it, the scenario's
    MoCap model has already added it).
    """
    e = _unit_normals(int(noise.seed) & 0xFFFFFFFF, int(frame) // BLOCK,
                      int(noise.stream))[int(frame) % BLOCK]
    if planar:
        x_m += noise.position_m * e[0]
        y_m += noise.position_m * e[1]
        yaw_rad += noise.yaw_rad * e[2]
    z = z_m + noise.z_m * e[3]
    rotation = rotation_rpy(noise.tilt_rad * e[4], noise.tilt_rad * e[5], yaw_rad)
    return Body6D((x_m * MM_PER_M, y_m * MM_PER_M, z * MM_PER_M), rotation)


def target_body(path: TargetPath, noise: PoseNoise, capture_ns: int, frame: int) -> Body6D:
    """The target's 6D body in frame ``frame`` captured at ``capture_ns`` [ns]: exactly at H
    (z = 0, yaw = 0) for a still target; at H(t) = ``path.position(capture_ns / 1e9)`` with
    ``noise`` (x, y, yaw, z, tilt; give it ``stream=TARGET_NOISE_STREAM``) for a moving one."""
    x, y = path.position(capture_ns / 1e9)
    if not path.moving:
        return pose_to_body6d(x, y, 0.0, 0.0)
    return noisy_body(x, y, 0.0, 0.0, noise, frame, planar=True)


@lru_cache(maxsize=8)
def _unit_normals(seed: int, block: int,
                  stream: int = NOISE_STREAM) -> tuple[tuple[float, ...], ...]:
    """BLOCK rows of 6 standard normals: frames block * BLOCK ... (block + 1) * BLOCK - 1."""
    rng = np.random.default_rng((seed, stream, block))
    return tuple(tuple(row) for row in rng.standard_normal((BLOCK, 6)).tolist())
