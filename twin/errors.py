"""Exception types of the twin; each carries the offending value and the rule it breaks."""

from __future__ import annotations

from typing import Any


class TwinError(Exception):
    """Root of every error the twin raises on purpose."""


class ScenarioError(TwinError):
    """A scenario (or sweep, or --set override) is invalid.

    Attributes:
        key: dotted path of the offending key, e.g. ``controller.rate_hz``.
        value: the value found there (``None`` when the key is missing).
        rule: what the value must satisfy, in words.
    """

    def __init__(self, key: str, value: Any, rule: str) -> None:
        self.key = key
        self.value = value
        self.rule = rule
        super().__init__(f"{key} = {value!r}: {rule}")


class ScenarioFileError(TwinError):
    """A scenario or sweep file cannot be read or parsed as TOML."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class NonFiniteInputError(TwinError, ValueError):
    """A control law or estimator received a NaN or infinite measurement."""

    def __init__(self, name: str, value: Any) -> None:
        self.name = name
        self.value = value
        super().__init__(f"{name} = {value!r}: must be finite")


class AssumptionError(TwinError, ValueError):
    """Radii that break Assumption 1: r_d > r_a > r_s, r_d < r_s + r_a, r_a^2 > r_d r_s."""

    def __init__(self, condition: str, values: dict[str, float]) -> None:
        self.condition = condition
        self.values = dict(values)
        shown = ", ".join(f"{k} = {v:g}" for k, v in values.items())
        super().__init__(f"Assumption 1 requires {condition} ({shown})")


class SimulationDivergedError(TwinError):
    """The physics produced a non-finite state or MuJoCo raised warnings.

    Attributes:
        time_s: simulation time at which divergence was detected [s].
        warnings: names of the MuJoCo warnings that fired (may be empty for a NaN state).
    """

    def __init__(self, time_s: float, detail: str, warnings: tuple[str, ...] = ()) -> None:
        self.time_s = time_s
        self.detail = detail
        self.warnings = tuple(warnings)
        extra = f" (MuJoCo warnings: {', '.join(warnings)})" if warnings else ""
        super().__init__(f"simulation diverged at t = {time_s:.4f} s: {detail}{extra}")


class RecordingError(TwinError):
    """A recording cannot be written or read back."""


class ProtocolError(TwinError):
    """A peer sent something the QTM or robot protocol does not allow."""


class LawError(TwinError):
    """A control law (built-in or a user's ``module:attribute``) misbehaved while running: it
    raised, or returned something that is not a finite turn rate with its declared diagnostics.

    Attributes:
        reference: the law as ``controller.law`` names it.
        value: what it returned (or the exception it raised).
        rule: what it must do, in words.
    """

    def __init__(self, reference: str, value: Any, rule: str) -> None:
        self.reference = reference
        self.value = value
        self.rule = rule
        super().__init__(f"law {reference!r} returned {value!r}: {rule}")


class LawFailedError(LawError):
    """A law's own code failed while running: it raised, called ``sys.exit``, or forked.

    ``value`` is the exception; the message says what the law did and when:
    ``law 'mylaw:law': at t = 0.010000 s it called sys.exit(7)``.
    """

    def __init__(self, reference: str, value: Any, rule: str) -> None:
        super().__init__(reference, value, rule)
        self.args = (f"law {reference!r}: {rule}",)

    def __str__(self) -> str:
        return str(self.args[0])


class SweepError(ScenarioError):
    """A sweep file, or the folder a sweep writes to, is invalid (exit status 2).

    ``key`` names the sweep-file key (``grid.controller.kappa``, ``runs``, ``--out``), ``value`` the
    offending value and ``rule`` what it must satisfy.
    """


class RunFolderError(ScenarioError):
    """An output folder cannot be used: not empty, locked by another run, or not writable.

    ``key`` is the option (``--out``), ``value`` the folder, ``rule`` why it is refused (exit 2).
    """


class BudgetError(ScenarioError):
    """A value that sets time, memory or work would cost more than the twin allows.

    ``key``/``value`` name the value; ``rule`` gives the arithmetic estimate and the limit.
    """


class DamagedRunError(RecordingError):
    """A run folder's files are missing or damaged; ``problems`` lists what is wrong."""

    def __init__(self, run_dir: str, problems: tuple[str, ...]) -> None:
        self.run_dir = run_dir
        self.problems = tuple(problems)
        super().__init__(f"{run_dir}: damaged run folder: {'; '.join(problems)}")


class SweepInterruptedError(TwinError):
    """The sweep stopped early (Ctrl-C, SIGTERM); the table holds every run that finished."""


class WorkerLostError(TwinError):
    """A worker process died (not an exception in a run): the runs it held are not recorded."""


class LabError(TwinError):
    """The lab link failed: QTM or the robot unreachable, the body missing, a lost connection."""


class PhysicsInputError(ScenarioError, ValueError):
    """A physics setting or command outside its domain (``key``, ``value``, ``rule``)."""


class CServerError(TwinError):
    """The C robot server is missing, or did not start."""


class DryRunError(TwinError):
    """The twin server could not be started or did not report its ports."""


class RobotProtocolError(ProtocolError):
    """A command line the robot protocol refuses; ``code`` is one of ``ERROR_CODES``."""

    def __init__(self, code: str, message: str) -> None:
        self.code = code
        self.message = message
        super().__init__(f"{code}: {message}")


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run: the sinks are closed and ``result`` holds the run so far
    (a ``twin.trace.run.RunResult``)."""

    def __init__(self, result: Any) -> None:
        super().__init__("run interrupted")
        self.result = result


class SinkSpecError(RecordingError, ValueError):
    """A ``SinkSpec`` field breaks its rule."""

    def __init__(self, field: str, value: Any, rule: str) -> None:
        self.field, self.value, self.rule = field, value, rule
        super().__init__(f"SinkSpec.{field} = {value!r}: {rule}")


class ParameterError(ScenarioError, ValueError):
    """A law or certificate parameter is out of range; ``key`` names the field."""
