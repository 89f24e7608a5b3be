"""``import apm``: the controllers, arm kinematics and closed-loop scenarios
of the aerial parallel manipulator with shared compliance, in-process and at
native speed. The same library functions as the ``apm`` command line stand
behind every call, so a ``Controller.step`` reply is an ``apm step`` reply
and ``scenario`` gives ``apm scenario --json``'s numbers; ``sweep`` runs a
scenario over controllers x a grid of configuration values x seeds, here
or on a Dask cluster (the ``sweep`` extra)."""

from ._apm import (
    Controller,
    __version__,
    controllers,
    faults,
    fk,
    frame_line,
    ik,
    presets,
    scenario,
    scenarios,
)
from ._errors import (
    ApmError,
    ConfigError,
    KinematicsError,
    ScenarioError,
    StepError,
    StepRejected,
    SweepError,
)
# Light: pandas and dask are imported by the first call of sweep.
from ._sweep import sweep


def __getattr__(name: str):
    # Frame, Reply and Config on first use: their module imports
    # dataclasses (and inspect), some 25-40 ms that `import apm` need not
    # pay.
    if name in ("Config", "Frame", "Reply"):
        from . import _types

        return getattr(_types, name)
    raise AttributeError(f"module 'apm' has no attribute {name!r}")


__all__ = [
    "ApmError",
    "Config",
    "ConfigError",
    "Controller",
    "Frame",
    "KinematicsError",
    "Reply",
    "ScenarioError",
    "StepError",
    "StepRejected",
    "SweepError",
    "__version__",
    "controllers",
    "faults",
    "fk",
    "frame_line",
    "ik",
    "presets",
    "scenario",
    "scenarios",
    "sweep",
]
