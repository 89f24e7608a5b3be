"""``import apm``: the controllers, arm kinematics and closed-loop scenarios
of the aerial parallel manipulator with shared compliance, in-process and at
native speed. The same library functions as the ``apm`` command line stand
behind every call, so a ``Controller.step`` reply is an ``apm step`` reply
and ``scenario`` gives ``apm scenario --json``'s numbers."""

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
)
from ._types import Config, Frame, Reply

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
    "__version__",
    "controllers",
    "faults",
    "fk",
    "frame_line",
    "ik",
    "presets",
    "scenario",
    "scenarios",
]
