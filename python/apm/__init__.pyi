"""Type stubs of ``apm`` (the extension ``apm._apm`` and ``apm._errors``)."""

from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str

_Vec = Union[npt.NDArray[np.float64], Sequence[float]]
#: One ``apm step`` frame: ``{"dt", "state": {"p", "v", "q", "omega"},
#: "accel_body", "reference": {"p", "v"?, "a"?, "yaw"?}, "ee_desired"?:
#: {"z_e", "theta_e", "psi_e"}, "servo_torques_nm"?}`` (README, "apm step
#: frame format").
Frame = Mapping[str, Any]
#: One ``apm step`` reply: ``status``, ``thrust_n``, ``attitude_rpy``,
#: ``thrust_vector``, ``reference_p``, ``reference_yaw``, ``force_estimate``,
#: ``torque_estimate``, ``arm_pose``, ``servo_angles_rad``,
#: ``torque_caps_nm``, ``active``, ``faults``.
Reply = Dict[str, Any]
#: A configuration: a dict as ``Controller.config()`` returns it, or TOML
#: text as ``apm config`` prints it.
Config = Union[Mapping[str, Any], str]

class ApmError(ValueError):
    """The message ``apm`` prints and the dotted path of the field."""

    message: str
    field: Optional[str]
    def __init__(self, message: str, field: Optional[str] = None) -> None: ...

class StepError(ApmError):
    """A frame ``apm step`` answers ``rejected``; the state is unchanged."""

class ConfigError(ApmError):
    """An unknown controller or a configuration ``apm config`` refuses."""

class ScenarioError(ApmError):
    """An unknown scenario, a refused option or a failed simulation."""

class KinematicsError(ApmError):
    """An unreachable pose, angles without a pose, or an unknown preset."""

class Controller:
    """A registered controller (``apm.list()["controllers"]``) and its state."""

    def __init__(
        self,
        name: str,
        config: Optional[Config] = None,
        vehicle: Union[str, Dict[str, Any], None] = None,
    ) -> None:
        """``config``: a dict or TOML text, whole (as ``config()`` returns
        it) or partial (``{"position_pd": {"kp": [30, 30, 40]}}``): its
        keys are laid over the default derived for ``vehicle`` (a preset's
        name, a TOML file, or a dict of a description) and the result is
        validated whole. A gain matrix may be given as its diagonal."""
    @property
    def name(self) -> str: ...
    def step(self, frame: Frame) -> Reply:
        """One ``apm step`` line in, its reply out; ``StepError`` where
        ``apm step`` answers ``rejected``."""
    def step_arrays(
        self,
        p: _Vec,
        v: _Vec,
        q: _Vec,
        omega: _Vec,
        accel: _Vec,
        ref_p: _Vec,
        ref_v: _Vec,
        ref_a: _Vec,
        yaw: float,
        ee: Optional[_Vec] = None,
        dt: float = 0.01,
        servo_torques_nm: Optional[_Vec] = None,
    ) -> Reply:
        """``step`` from numbers (SI, world / body frames as in the frame);
        every vector of the reply a float64 numpy array."""
    def reset(self) -> None: ...
    def config(self) -> Dict[str, Any]: ...
    def config_toml(self) -> str: ...

def list() -> Dict[str, Dict[str, str]]:
    """``apm list``: {"presets" | "scenarios" | "controllers" | "faults":
    {name: description}}."""

def frame_line(frame: Frame) -> str:
    """The ``apm step`` line of a frame (compact JSON)."""

def ik(z_e: float, theta_e: float, psi_e: float, preset: str = "default") -> Dict[str, Any]:
    """``apm ik --json``: servo angles (rad) and x_e (m) for a pose."""

def fk(theta1: float, theta2: float, theta3: float, preset: str = "default") -> Dict[str, Any]:
    """``apm fk --json``: the pose for servo angles (rad)."""

def scenario(
    name: str,
    controller: Union[str, Controller],
    seed: int = 1,
    **options: Any,
) -> Dict[str, Any]:
    """``apm scenario NAME --json`` plus ``series``: {run: {column:
    float64 array}}; ``options`` are ``apm scenario``'s flags: ``base`` and
    ``arm`` (``"stiff"`` | ``"compliant"``), ``k_psi`` and ``fault_at``
    (numbers), ``realism`` (``"lab"`` | ``"ideal"``), ``fault``
    (``"accel-spike"``, ...), ``move`` (``"descend-3m"``, ...),
    ``vehicle`` (as ``Controller``'s: plant and controller alike), and
    ``config`` (a dict or TOML text, whole or partial, laid over the
    default as ``Controller``'s); ``None`` leaves one at its default,
    any other keyword is a ``ScenarioError``. Releases the GIL while it
    runs."""

__all__ = [
    "ApmError",
    "ConfigError",
    "Controller",
    "KinematicsError",
    "ScenarioError",
    "StepError",
    "__version__",
    "fk",
    "frame_line",
    "ik",
    "list",
    "scenario",
]
