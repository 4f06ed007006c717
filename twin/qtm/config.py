"""Settings and counters of the twin's QTM RT server."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from twin.paths import LOGS_DIR
from twin.qtm.identity import QTM_VERSION_REPLY
from twin.qtm.markers import MarkerNoise

DEFAULT_QTM_PORT = 22223
DEFAULT_SAVE_DIR = LOGS_DIR / "qtm_saves"
"""Where ``Save`` writes unless told otherwise (never the working directory)."""


@dataclass(frozen=True)
class QtmServerConfig:
    """Settings of the twin's QTM RT server.

    host: address to bind (loopback unless told otherwise).
    port: TCP port; 0 picks a free one (see ``QtmServer.port`` after ``start``).
    body_names: rigid bodies in data order (``GetParameters 6D``); the first wears the cap.
    frequency_hz: rate at which the producer publishes frames [Hz].
    capture_time_s: length of a capture (General/Capture_Time) [s]; 0: until Stop.
    max_clients: simultaneous connections served (QTM itself allows 10).
    max_buffered_bytes: unsent bytes per client before frames to it are dropped [bytes].
    qtm_version: text of the ``QTMVersion`` answer (QTM's form, ``identity``).
    wait_for_trigger: a ``Start`` waits for ``Trig`` (General/Start_On_External_Trigger).
    password: the ``TakeControl`` password; None: any (QTM's "allow all clients control").
    save_dir: folder of the ``Save`` exports (the only place ``Save`` writes).
    marker_noise: noise, occlusion and seed of the 3D markers (``qtm_markers``).
    scenario_name: what ``Load`` reports as the twin's "file".
    idle_timeout_s: a connection that sent no whole packet for this long and neither streams
      frames nor holds control is closed [s] (so idle connections cannot hold every slot).
    """

    host: str = "127.0.0.1"
    port: int = DEFAULT_QTM_PORT
    body_names: tuple[str, ...] = ("khepera",)
    frequency_hz: float = 100.0
    capture_time_s: float = 0.0
    max_clients: int = 10
    max_buffered_bytes: int = 64 * 1024
    qtm_version: str = QTM_VERSION_REPLY
    wait_for_trigger: bool = False
    password: str | None = None
    save_dir: Path = DEFAULT_SAVE_DIR
    marker_noise: MarkerNoise = field(default_factory=MarkerNoise)
    scenario_name: str = "scenario"
    idle_timeout_s: float = 30.0


@dataclass
class ServerStats:
    """Counters for tests and the log."""

    accepted: int = 0
    refused: int = 0
    frames_published: int = 0
    frames_sent: int = 0
    frames_dropped: int = 0
    errors_sent: int = 0
    protocol_closes: int = 0
    events_sent: int = 0
    idle_closes: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)
