"""The exceptions of ``apm``: all are ``ValueError``s under ``ApmError``,
with messages in Python terms (``config["position_pd"]["kp"]``,
``controller=``, ``k_psi=``)."""

from __future__ import annotations

# No `typing` import: it would be most of `import apm`'s time (about 20 ms
# of 27), and with postponed annotations the hints below are never
# evaluated.


class ApmError(ValueError):
    """Base of the package's errors: ``message`` (also ``str(e)``) and
    ``field``, the dotted path of the offending entry (``None`` where
    nothing narrower than the whole input is to blame)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field

    def __reduce__(self):  # picklable across processes
        return (type(self), (self.message, self.field))


class StepRejected(ApmError):
    """A frame ``apm step`` answers ``rejected`` (its ``error`` is the
    message); the controller's state is unchanged. ``field`` is the frame
    key (``dt``, ``state.q``, ``reference.v``, ``reference.p[2]``) or, for
    a computed value that is not safe, the command field."""


#: The name of ``StepRejected`` before 0.2 (the same class).
StepError = StepRejected


class ConfigError(ApmError):
    """A controller name, configuration or vehicle that is refused.
    ``key`` is the dotted path of the entry at fault (``mass_kg``,
    ``translational_admittance.params.stiffness``, ``name``, ``vehicle``;
    also ``field``), ``value`` the value given there (``None`` where there
    is none, e.g. a missing key)."""

    def __init__(self, message: str, key: str | None = None, value: object = None) -> None:
        super().__init__(message, key)
        self.key = key
        self.value = value

    def __reduce__(self):
        return (type(self), (self.message, self.key, self.value))


class ScenarioError(ApmError):
    """An unknown scenario, a refused option or a failed simulation;
    ``field`` the keyword argument (``k_psi``, ``fault_at``, ``move``)."""


class KinematicsError(ApmError):
    """An unreachable pose, servo angles without a pose, or an unknown
    preset (``apm ik`` / ``apm fk``'s message)."""
