"""Typed records of ``apm``: a frame, a reply and a configuration, each
convertible to and from the dicts ``Controller.step`` and
``Controller.config`` use."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

_ZERO = (0.0, 0.0, 0.0)


def _floats(xs) -> list:
    return [float(x) for x in xs]


@dataclass
class Frame:
    """One ``apm step`` frame, flat (the arguments of
    ``Controller.step_arrays``): ``p``, ``v``, ``ref_p``, ``ref_v``,
    ``ref_a`` world frame (m, m/s, m/s²), ``q`` the attitude ``[w, x, y,
    z]`` body→world, ``omega`` body rates (rad/s), ``accel_body`` the
    accelerometer's specific force (m/s²), ``yaw`` rad (``None`` holds the
    present yaw), ``ee`` the arm pose ``[z_e, theta_e, psi_e]`` (or
    ``None``), ``dt`` s, ``servo_torques_nm`` (or ``None``).
    ``Controller.step`` takes one as it takes the dict ``to_dict()``
    gives."""

    p: list
    v: list
    q: list
    omega: list
    accel_body: list
    ref_p: list
    ref_v: list = field(default_factory=lambda: list(_ZERO))
    ref_a: list = field(default_factory=lambda: list(_ZERO))
    yaw: float | None = 0.0
    ee: list | None = None
    dt: float = 0.01
    servo_torques_nm: list | None = None

    def to_dict(self) -> dict:
        """The frame as ``apm step`` reads it (README, "apm step frame
        format")."""
        d: dict = {
            "dt": float(self.dt),
            "state": {"p": _floats(self.p), "v": _floats(self.v), "q": _floats(self.q),
                      "omega": _floats(self.omega)},
            "accel_body": _floats(self.accel_body),
            "reference": {"p": _floats(self.ref_p), "v": _floats(self.ref_v),
                          "a": _floats(self.ref_a),
                          "yaw": None if self.yaw is None else float(self.yaw)},
        }
        if self.ee is not None:
            z_e, theta_e, psi_e = _floats(self.ee)
            d["ee_desired"] = {"z_e": z_e, "theta_e": theta_e, "psi_e": psi_e}
        if self.servo_torques_nm is not None:
            d["servo_torques_nm"] = _floats(self.servo_torques_nm)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Frame:
        """The frame of an ``apm step`` frame dict (absent optional keys at
        their defaults)."""
        s, r, e = d["state"], d["reference"], d.get("ee_desired")
        return cls(
            p=_floats(s["p"]), v=_floats(s["v"]), q=_floats(s["q"]), omega=_floats(s["omega"]),
            accel_body=_floats(d["accel_body"]), ref_p=_floats(r["p"]),
            ref_v=_floats(r.get("v", _ZERO)), ref_a=_floats(r.get("a", _ZERO)),
            yaw=r.get("yaw", 0.0),
            ee=None if e is None else [e["z_e"], e["theta_e"], e["psi_e"]],
            dt=d["dt"], servo_torques_nm=d.get("servo_torques_nm"),
        )


@dataclass
class Reply:
    """One ``apm step`` reply (a command): ``Reply.from_dict(c.step(f))``."""

    status: str
    thrust_n: float
    attitude_rpy: list
    thrust_vector: list
    reference_p: list
    reference_yaw: float
    force_estimate: list
    torque_estimate: list
    arm_pose: list
    servo_angles_rad: list
    torque_caps_nm: list
    active: list
    faults: list

    @classmethod
    def from_dict(cls, d: dict) -> Reply:
        """The reply of a ``Controller.step`` (or ``step_arrays``) dict;
        numpy arrays become lists."""
        plain = {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in d.items()}
        return cls(**{f.name: plain[f.name] for f in fields(cls)})

    def to_dict(self) -> dict:
        """The dict ``Controller.step`` returns, keys sorted as ``apm step``
        prints them."""
        return {k: getattr(self, k) for k in sorted(f.name for f in fields(self))}


@dataclass
class Config:
    """A configuration: ``values`` a dict, whole (as
    ``Controller.config()`` returns it) or partial (``{"position_pd":
    {"kp": [30, 30, 40]}}``, laid over the default).
    ``apm.Controller(name, config=Config(...))`` takes one as it takes the
    dict."""

    values: dict = field(default_factory=dict)

    @classmethod
    def of(cls, controller) -> Config:
        """The full effective configuration of an ``apm.Controller``."""
        return cls(controller.config())
