"""The twin's QTM measurement: a state machine with QTM's replies and events (no I/O here).

Phases and what the RT clients see (frames flow in PREVIEW, WAITING, CAPTURING and PLAYING):

    CLOSED --New--> PREVIEW --Start--> CAPTURING --Stop / time over--> STOPPED --Save--> SAVED
                    PREVIEW --Start (wait for trigger)--> WAITING --Trig--> CAPTURING
    CLOSED | STOPPED | SAVED --Load--> FILE --Start RTFromFile--> PLAYING --Stop--> FILE
    PREVIEW | WAITING --Close--> CLOSED;   FILE | STOPPED | SAVED | PLAYING --Close--> CLOSED

Every Close that closes something sends Connection Closed (2), as QTM does; closing RT from file
sends RT From File Stopped (9) first.

``twin serve`` starts in PREVIEW (QTM connected to its cameras, real-time preview running), so an
unchanged lab script that never takes control streams at once. Every command below needs control
(``TakeControl``); the others get "You must be master to issue this command". A ``Load`` from
PREVIEW closes the camera connection first (QTM refuses with "Active camera connection exists";
the twin accepts so that the SDK's 6DOF example runs unchanged). The events (numbers as in
``qtm_rt.QRTEvent``) are returned for the server to push to every client.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class Phase(Enum):
    CLOSED = "closed"
    PREVIEW = "preview"
    WAITING = "waiting for trigger"
    CAPTURING = "capturing"
    STOPPED = "capture stopped"
    SAVED = "capture saved"
    FILE = "file open"
    PLAYING = "rt from file"


class Event:
    """Event numbers of the RT protocol (the stock client's ``QRTEvent``)."""

    CONNECTED = 1
    CONNECTION_CLOSED = 2
    CAPTURE_STARTED = 3
    CAPTURE_STOPPED = 4
    RT_FROM_FILE_STARTED = 8
    RT_FROM_FILE_STOPPED = 9
    WAITING_FOR_TRIGGER = 10
    QTM_SHUTTING_DOWN = 12
    CAPTURE_SAVED = 13
    TRIGGER = 16


STATE_EVENT = {
    Phase.CLOSED: Event.CONNECTION_CLOSED, Phase.PREVIEW: Event.CONNECTED,
    Phase.WAITING: Event.WAITING_FOR_TRIGGER, Phase.CAPTURING: Event.CAPTURE_STARTED,
    Phase.STOPPED: Event.CAPTURE_STOPPED, Phase.SAVED: Event.CAPTURE_STOPPED,
    Phase.FILE: Event.RT_FROM_FILE_STOPPED, Phase.PLAYING: Event.RT_FROM_FILE_STARTED,
}
"""What ``GetState`` answers in each phase (the last state event, never 11-13)."""

STREAMING = (Phase.PREVIEW, Phase.WAITING, Phase.CAPTURING, Phase.PLAYING)
NOT_MASTER = "You must be master to issue this command"
MAX_LABEL = 64


@dataclass(frozen=True)
class Outcome:
    """A command's result: the reply text (command packet) or an error text, and the events."""

    reply: str | None = None
    error: str | None = None
    events: tuple[int, ...] = ()
    new_clock: bool = False  # frame numbers and timestamps restart at 1 and 0
    capture: bool = False    # a capture starts with the next frame


def ok(reply: str, *events: int, new_clock: bool = False, capture: bool = False) -> Outcome:
    return Outcome(reply, None, tuple(events), new_clock, capture)


def refuse(text: str) -> Outcome:
    return Outcome(None, text)


class Measurement:
    """The phase, who has control, the loaded "file" and the trigger setting."""

    def __init__(self, wait_for_trigger: bool = False, password: str | None = None) -> None:
        self.phase = Phase.PREVIEW
        self.wait_for_trigger = wait_for_trigger
        self.password = password
        self.master: object | None = None
        self.loaded: str | None = None

    @property
    def streaming(self) -> bool:
        return self.phase in STREAMING

    # -- control -------------------------------------------------------------------------------
    def take_control(self, who: object, name: str, password: str | None) -> Outcome:
        if self.master is who:
            return ok("You are already master")
        if self.master is not None:
            return refuse(f"{getattr(self.master, 'name', 'another client')} is already master")
        if self.password is not None and password != self.password:
            return refuse("Wrong or missing password")
        self.master = who
        return ok("You are now master")

    def release_control(self, who: object) -> Outcome:
        if self.master is not who:
            return ok("You are already a regular client")
        self.master = None
        return ok("You are now a regular client")

    def forget(self, who: object) -> None:
        """A client disconnected: its control ends."""
        if self.master is who:
            self.master = None

    # -- measurement commands (the caller checked control) -------------------------------------
    def new(self) -> Outcome:
        if self.phase in (Phase.PREVIEW, Phase.WAITING, Phase.CAPTURING):
            return ok("Already connected")
        if self.phase == Phase.STOPPED:
            return refuse("The previous measurement has not been saved or closed")
        if self.phase == Phase.PLAYING:
            return refuse("RT from file running; Stop or Close it first")
        self.phase = Phase.PREVIEW
        return ok("Creating new connection", Event.CONNECTED, new_clock=True)

    def close(self) -> Outcome:
        phase = self.phase
        if phase == Phase.CAPTURING:
            return refuse("Measurement is running; Stop it first")
        if phase == Phase.CLOSED:
            return ok("No connection to close")
        self.phase = Phase.CLOSED
        self.loaded = None
        if phase in (Phase.PREVIEW, Phase.WAITING):
            return ok("Closing connection", Event.CONNECTION_CLOSED)
        if phase == Phase.PLAYING:
            return ok("Closing file", Event.RT_FROM_FILE_STOPPED, Event.CONNECTION_CLOSED)
        return ok("Closing file", Event.CONNECTION_CLOSED)

    def start(self, rt_from_file: bool) -> Outcome:
        phase = self.phase
        if rt_from_file:
            if phase == Phase.PLAYING:
                return refuse("RT from file already running")
            if phase not in (Phase.FILE, Phase.STOPPED, Phase.SAVED):
                return refuse("No file open")
            self.phase = Phase.PLAYING
            return ok("Starting RT from file", Event.RT_FROM_FILE_STARTED, new_clock=True)
        if phase in (Phase.WAITING, Phase.CAPTURING):
            return refuse("Measurement is already running")
        if phase != Phase.PREVIEW:
            return refuse("Not connected. Create connection with new")
        if self.wait_for_trigger:
            self.phase = Phase.WAITING
            return ok("Starting measurement", Event.WAITING_FOR_TRIGGER)
        self.phase = Phase.CAPTURING
        return ok("Starting measurement", Event.CAPTURE_STARTED, capture=True)

    def trig(self) -> Outcome:
        if self.phase != Phase.WAITING:
            return refuse("QTM not waiting for trig")
        self.phase = Phase.CAPTURING
        return ok("Trig ok", Event.TRIGGER, Event.CAPTURE_STARTED, capture=True)

    def stop(self) -> Outcome:
        if self.phase == Phase.CAPTURING:
            self.phase = Phase.STOPPED
            return ok("Stopping measurement", Event.CAPTURE_STOPPED)
        if self.phase == Phase.WAITING:
            self.phase = Phase.PREVIEW
            return ok("Stopping measurement", Event.CAPTURE_STOPPED)
        if self.phase == Phase.PLAYING:
            self.phase = Phase.FILE
            return ok("Stopping measurement", Event.RT_FROM_FILE_STOPPED)
        return refuse("No measurement is running")

    def end_of_data(self) -> Outcome:
        """The capture time is over or the scenario ended: an ongoing capture/playback stops."""
        if self.phase == Phase.CAPTURING:
            self.phase = Phase.STOPPED
            return ok("", Event.CAPTURE_STOPPED)
        if self.phase == Phase.PLAYING:
            self.phase = Phase.FILE
            return ok("", Event.RT_FROM_FILE_STOPPED)
        return ok("")

    def load(self, name: str) -> Outcome:
        if not name:
            return refuse("Missing file name")
        if self.phase in (Phase.WAITING, Phase.CAPTURING, Phase.PLAYING):
            return refuse("Measurement is running; Stop it first")
        if self.phase == Phase.STOPPED:
            return refuse("Current measurement not saved")
        events = (Event.CONNECTION_CLOSED,) if self.phase == Phase.PREVIEW else ()
        self.phase = Phase.FILE
        self.loaded = name
        return ok("Measurement loaded", *events)

    def can_save(self) -> Outcome | None:
        """None when there is a capture to save, else the refusal."""
        if self.phase in (Phase.STOPPED, Phase.SAVED):
            return None
        if self.phase == Phase.CAPTURING:
            return refuse("Measurement is running; Stop it first")
        return refuse("No measurement to save")

    def saved(self, reply: str) -> Outcome:
        self.phase = Phase.SAVED
        return ok(reply, Event.CAPTURE_SAVED)

    def set_event(self, label: str) -> Outcome:
        if len(label) > MAX_LABEL:
            return refuse("Event label too long")
        if self.phase != Phase.CAPTURING:
            return refuse("QTM is not capturing")
        return ok("Event set")
