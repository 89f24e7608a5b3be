#!/usr/bin/env python3
"""A ROS 2-style controller node, without ROS: ``apm.Controller`` in a
100 Hz timer callback, against a fake vehicle.

The shape is an rclpy node's — a state "subscription" stores the latest
odometry, a timer callback runs one control step and "publishes" the
attitude/thrust setpoint and the servo angles — but the executor is a plain
loop over simulated time, and the vehicle is a rigid body of the paper's
3.53 kg with an ideal attitude loop (it takes the commanded roll, pitch and
thrust at once), pushed by a constant 3 N along +y from t = 2 s (the string
pull of the paper's fig. 6). With
``paper-compliant`` the base yields to the push (translational admittance,
K_v = 25 N/m) instead of fighting it.

In a real node, replace ``FakeExecutor`` with ``rclpy.spin`` and the
``on_*`` methods with subscription callbacks; the control code is unchanged:

    self.create_timer(0.01, self.on_timer)
    self.create_subscription(Odometry, "odom", self.on_odometry, 10)

Run: ``python/.venv/bin/python python/examples/ros2_style_node.py``
(``--controller NAME``, ``--duration S``).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field

import numpy as np

import apm

GRAVITY_MPS2 = 9.81
MASS_KG = 3.53  # the paper's vehicle (PaperConfig mass_kg)


@dataclass
class Odometry:
    """What a state estimator would publish (world frame, SI)."""

    p: np.ndarray
    v: np.ndarray
    q: np.ndarray  # [w, x, y, z], body -> world
    omega: np.ndarray  # body rates, rad/s
    accel_body: np.ndarray  # accelerometer specific force, body, m/s^2


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """[w, x, y, z] of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def rotation(q: np.ndarray) -> np.ndarray:
    """The body -> world rotation matrix of a unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@dataclass
class FakeVehicle:
    """A rigid body of the paper's mass whose attitude loop is ideal: it
    takes the commanded roll, pitch, yaw and thrust at once, and moves
    under thrust, gravity and an external force. Its accelerometer reads
    the specific force (thrust + external) / m in the body frame."""

    p: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    thrust_n: float = MASS_KG * GRAVITY_MPS2

    def command(self, attitude_rpy, thrust_n: float) -> None:
        self.q = quaternion_from_rpy(*attitude_rpy)
        self.thrust_n = float(thrust_n)

    def advance(self, dt: float, external_n: np.ndarray) -> Odometry:
        r = rotation(self.q)
        specific_force_world = (r[:, 2] * self.thrust_n + external_n) / MASS_KG
        a = specific_force_world - np.array([0.0, 0.0, GRAVITY_MPS2])
        self.v = self.v + a * dt
        self.p = self.p + self.v * dt
        return Odometry(self.p.copy(), self.v.copy(), self.q.copy(), np.zeros(3), r.T @ specific_force_world)


class ControllerNode:
    """The node: latest odometry and setpoint in, a command out per tick."""

    def __init__(self, controller: str, rate_hz: float = 100.0) -> None:
        self.controller = apm.Controller(controller)
        self.period_s = 1.0 / rate_hz
        self.odometry: Odometry | None = None
        self.setpoint_p = np.array([0.0, 0.0, 1.0])
        self.zeros = np.zeros(3)
        self.arm_pose = np.array([0.175, 0.0, 0.0])  # z_e m, theta_e, psi_e rad
        self.published: list[dict] = []
        self.rejected = 0

    # -- "subscriptions" ---------------------------------------------------
    def on_odometry(self, msg: Odometry) -> None:
        self.odometry = msg

    # -- "timer" -------------------------------------------------------------
    def on_timer(self) -> dict | None:
        if self.odometry is None:
            return None
        o = self.odometry
        try:
            cmd = self.controller.step_arrays(
                o.p, o.v, o.q, o.omega, o.accel_body,
                self.setpoint_p, self.zeros, self.zeros, 0.0,
                ee=self.arm_pose, dt=self.period_s,
            )
        except apm.StepRejected as e:  # the state is unchanged: hold the last command
            self.rejected += 1
            print(f"rejected ({e.field}): {e.message}")
            return None
        self.published.append(cmd)  # "publish": attitude + thrust, servo angles
        return cmd


class FakeExecutor:
    """Spins the node's timer over simulated time with the fake vehicle."""

    def __init__(self, node: ControllerNode, vehicle: FakeVehicle) -> None:
        self.node, self.vehicle = node, vehicle

    def spin(self, duration_s: float, push_from_s: float = 2.0, push_n: float = 3.0) -> None:
        dt = self.node.period_s
        steps = int(round(duration_s / dt))
        for k in range(steps):
            t = k * dt
            external = np.array([0.0, push_n if t >= push_from_s else 0.0, 0.0])
            self.node.on_odometry(self.vehicle.advance(dt, external))
            cmd = self.node.on_timer()
            if cmd is not None:
                self.vehicle.command(cmd["attitude_rpy"], cmd["thrust_n"])
            if k % int(round(1.0 / dt)) == 0 or k == steps - 1:
                y = self.vehicle.p[1]
                ref_y = cmd["reference_p"][1] if cmd else math.nan
                f_y = cmd["force_estimate"][1] if cmd else math.nan
                print(f"t {t:5.2f} s  y {y:+.4f} m  reference y {ref_y:+.4f} m  "
                      f"force estimate y {f_y:+.3f} N  status {cmd['status'] if cmd else '-'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="paper-compliant")
    ap.add_argument("--duration", type=float, default=8.0)
    args = ap.parse_args()
    node = ControllerNode(args.controller)
    FakeExecutor(node, FakeVehicle()).spin(args.duration)
    print(f"{len(node.published)} commands published, {node.rejected} frames rejected")


if __name__ == "__main__":
    main()
