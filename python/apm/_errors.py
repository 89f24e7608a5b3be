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


class SweepError(ApmError):
    """A sweep that cannot be planned; nothing has run and nothing has been
    submitted to a cluster. ``field`` is the argument of ``apm.sweep`` at
    fault (``scenario``, ``controllers``, ``grid``, ``seeds``,
    ``realism``), ``key`` the grid key where the error is about one
    (``force_estimator_alpha``), ``value`` the level given there."""

    def __init__(
        self, message: str, field: str | None = None, key: str | None = None, value: object = None
    ) -> None:
        super().__init__(message, field)
        self.key = key
        self.value = value

    def __reduce__(self):
        return (type(self), (self.message, self.field, self.key, self.value))
