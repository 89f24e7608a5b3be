"""Type stubs of ``apm`` (the extension ``apm._apm`` and ``apm._errors``)."""

from dataclasses import dataclass
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Union, final

import numpy as np
import numpy.typing as npt

__version__: str

_Vec = Union[npt.NDArray[np.float64], Sequence[float]]
#: A frame as a dict: ``{"dt", "state": {"p", "v", "q", "omega"},
#: "accel_body", "reference": {"p", "v"?, "a"?, "yaw"?}, "ee_desired"?:
#: {"z_e", "theta_e", "psi_e"}, "servo_torques_nm"?}`` (README, "apm step
#: frame format"), or a ``Frame``.
_FrameLike = Union[Mapping[str, Any], "Frame"]
#: A configuration: a dict (whole or partial), a ``Config``, or TOML text.
_ConfigLike = Union[Mapping[str, Any], "Config", str]

@dataclass
class Frame:
    """One ``apm step`` frame, flat (``step_arrays``'s arguments)."""

    p: List[float]
    v: List[float]
    q: List[float]
    omega: List[float]
    accel_body: List[float]
    ref_p: List[float]
    ref_v: List[float] = ...
    ref_a: List[float] = ...
    yaw: Optional[float] = 0.0
    ee: Optional[List[float]] = None
    dt: float = 0.01
    servo_torques_nm: Optional[List[float]] = None
    def to_dict(self) -> Dict[str, Any]: ...
    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Frame: ...

@dataclass
class Reply:
    """One ``apm step`` reply: ``Reply.from_dict(c.step(frame))``."""

    status: str
    thrust_n: float
    attitude_rpy: List[float]
    thrust_vector: List[float]
    reference_p: List[float]
    reference_yaw: float
    force_estimate: List[float]
    torque_estimate: List[float]
    arm_pose: List[float]
    servo_angles_rad: List[float]
    torque_caps_nm: List[float]
    active: List[str]
    faults: List[str]
    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Reply: ...
    def to_dict(self) -> Dict[str, Any]: ...

@dataclass
class Config:
    """A configuration dict, whole or partial."""

    values: Dict[str, Any] = ...
    @classmethod
    def of(cls, controller: Controller) -> Config: ...

class ApmError(ValueError):
    """The message ``apm`` prints and the dotted path of the field."""

    message: str
    field: Optional[str]
    def __init__(self, message: str, field: Optional[str] = None) -> None: ...

class StepRejected(ApmError):
    """A frame ``apm step`` answers ``rejected``; the state is unchanged."""

StepError = StepRejected

class ConfigError(ApmError):
    """An unknown controller, or a configuration or vehicle refused;
    ``key`` (also ``field``) the dotted path, ``value`` the value given."""

    key: Optional[str]
    value: object
    def __init__(self, message: str, key: Optional[str] = None, value: object = None) -> None: ...

class ScenarioError(ApmError):
    """An unknown scenario, a refused option or a failed simulation."""

class KinematicsError(ApmError):
    """An unreachable pose, angles without a pose, or an unknown preset."""

class SweepError(ApmError):
    """A sweep that cannot be planned (nothing ran or was submitted);
    ``field`` the argument at fault, ``key`` the grid key, ``value`` the
    level given there."""

    key: Optional[str]
    value: object
    def __init__(
        self,
        message: str,
        field: Optional[str] = None,
        key: Optional[str] = None,
        value: object = None,
    ) -> None: ...

@final
class Controller:
    """A registered controller (``apm.controllers()``) and its state."""

    def __new__(
        cls,
        name: str,
        config: Optional[_ConfigLike] = None,
        vehicle: Union[str, Dict[str, Any], None] = None,
    ) -> Controller:
        """``config``: a dict or TOML text, whole (as ``config()`` returns
        it) or partial (``{"position_pd": {"kp": [30, 30, 40]}}``): its
        keys are laid over the default derived for ``vehicle`` (a preset's
        name, a TOML file, or a dict of a description) and the result is
        validated whole. A gain matrix may be given as its diagonal."""
    @property
    def name(self) -> str: ...
    def step(self, frame: _FrameLike) -> Dict[str, Any]:
        """One ``apm step`` line in, its reply out; ``StepRejected`` where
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
    ) -> Dict[str, Any]:
        """``step`` from numbers (SI, world / body frames as in the frame);
        every vector of the reply a float64 numpy array."""
    def reset(self) -> None: ...
    def config(self) -> Dict[str, Any]: ...
    def config_toml(self) -> str: ...

def controllers() -> Dict[str, str]:
    """``apm list``'s controllers: {registry name: description}."""

def scenarios() -> Dict[str, str]:
    """``apm list``'s scenarios: {name: description}."""

def faults() -> Dict[str, str]:
    """``apm list``'s faults: {name: description}."""

def presets() -> Dict[str, str]:
    """``apm list``'s link presets: {name: description}."""

def frame_line(frame: Mapping[str, Any]) -> str:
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

def sweep(
    scenario: str,
    controllers: Union[str, Sequence[str]],
    grid: Mapping[str, Any],
    seeds: Iterable[int],
    client: Any = None,
    *,
    realism: str = "lab",
    chunk_size: Optional[int] = None,
    threads: Optional[int] = None,
) -> Any:
    """Every run of ``scenario`` for each controller x each combination of
    the grid's levels ({key: levels}) x each seed, as a pandas DataFrame
    (one row per run: ``run``, ``scenario``, ``controller``, ``seed``, the
    grid keys, the metrics, ``crashed``, ``rejected_steps``,
    ``nonfinite_commands``, ``sim_s``, ``error``), in this process on
    ``threads`` threads or, with a ``dask.distributed.Client``, on its
    cluster in chunks of ``chunk_size`` runs; the same rows bit for bit.
    ``SweepError`` before anything runs; ``ImportError`` without the
    ``sweep`` extra (pandas). Returns a ``pandas.DataFrame`` (``Any`` here:
    pandas is not a dependency of the stubs)."""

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
