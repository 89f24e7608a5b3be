"""The exceptions of ``apm``: each carries the message the ``apm`` command
line prints for the same input and the field it is about."""

from __future__ import annotations

# No `typing` import: it would be most of `import apm`'s time (about 20 ms
# of 27), and with postponed annotations the hints below are never
# evaluated.


class ApmError(ValueError):
    """Base of the package's errors: ``message`` as ``apm`` prints it,
    ``field`` the dotted path of the offending entry (``None`` where
    nothing narrower than the whole input is to blame)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field

    def __reduce__(self):  # picklable across processes
        return (type(self), (self.message, self.field))


class StepError(ApmError):
    """A frame ``apm step`` answers ``rejected``; the controller's state is
    unchanged. ``field`` is the frame key (``dt``, ``state.q``,
    ``reference.v``, ``reference.p[2]``) or, for a computed value that is
    not safe, the command field."""


class ConfigError(ApmError):
    """A controller name or configuration ``apm config`` refuses; ``field``
    is the configuration key (``mass_kg``,
    ``translational_admittance.params.stiffness``) where it can be told."""


class ScenarioError(ApmError):
    """An unknown scenario, a refused option or a failed simulation
    (``apm scenario``'s message)."""


class KinematicsError(ApmError):
    """An unreachable pose, servo angles without a pose, or an unknown
    preset (``apm ik`` / ``apm fk``'s message)."""
