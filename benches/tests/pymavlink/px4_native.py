"""PX4's own position controller on the same SIH flight as `apm sitl`.

The floor the hover targets are measured against: the same vehicle, the
same estimator, the same flight plan's hover (1.5 m, figures over 8-28 s
after the first setpoint), but PX4's mc_pos_control closing the loop on
position setpoints (SET_POSITION_TARGET_LOCAL_NED, OFFBOARD) instead of
`apm fly`'s attitude and thrust.

    python px4_native.py URL [--duration S]

URL is PX4's offboard link (udpin:127.0.0.1:14541 for instance 1); PX4
must be running and ready. Prints one JSON object: the hover error RMS
and maximum (PX4's estimate against the setpoint) and the tilt maximum,
as `apm sitl` computes them.
"""

import argparse
import json
import math
import time

from pymavlink import mavutil

HOVER_Z = 1.5
PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6


def setpoint(t):
    """The plan's hover part, world ENU: rest 1 s, a 3 s climb to 1.5 m."""
    if t < 1.0:
        return 0.0
    if t < 4.0:
        return HOVER_Z * (t - 1.0) / 3.0
    return HOVER_Z


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("--duration", type=float, default=28.0)
    args = ap.parse_args()
    m = mavutil.mavlink_connection(args.url, source_system=255, source_component=190)
    m.wait_heartbeat(timeout=10)
    start = time.monotonic()
    next_send = start
    asked = False
    pos = None
    samples = []
    tilt = []
    # ENU setpoint -> NED for PX4: x_ned = y_enu, y_ned = x_enu, z_ned = -z_enu.
    type_mask = 0b0000_1111_1111_1000  # position only, yaw below
    while True:
        now = time.monotonic()
        t = now - start
        if t > args.duration:
            break
        if now >= next_send:
            z = setpoint(t)
            m.mav.set_position_target_local_ned_send(
                0, m.target_system, m.target_component,
                mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                type_mask & ~(1 << 10),  # yaw given
                0.0, 0.0, -z, 0, 0, 0, 0, 0, 0, 0.0, 0.0)
            next_send += 0.02
            if t >= 1.0 and not asked:
                m.mav.command_long_send(
                    m.target_system, m.target_component,
                    mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                    mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    PX4_CUSTOM_MAIN_MODE_OFFBOARD, 0, 0, 0, 0, 0)
                m.mav.command_long_send(
                    m.target_system, m.target_component,
                    mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                    1, 0, 0, 0, 0, 0, 0)
                asked = True
        msg = m.recv_match(type=["LOCAL_POSITION_NED", "ATTITUDE"], blocking=True,
                           timeout=0.005)
        if msg is None:
            continue
        if msg.get_type() == "LOCAL_POSITION_NED":
            if 8.0 <= t <= 28.0:
                # error against the setpoint (0, 0, 1.5) ENU
                e = math.sqrt(msg.x ** 2 + msg.y ** 2 + (-msg.z - HOVER_Z) ** 2)
                samples.append(e)
        elif msg.get_type() == "ATTITUDE" and 8.0 <= t <= 28.0:
            c = math.cos(msg.roll) * math.cos(msg.pitch)
            tilt.append(math.degrees(math.acos(max(-1.0, min(1.0, c)))))
    rms = math.sqrt(sum(e * e for e in samples) / len(samples)) if samples else float("nan")
    print(json.dumps({
        "controller": "px4-native",
        "hover_rms_m": rms,
        "hover_max_m": max(samples) if samples else float("nan"),
        "hover_tilt_deg": max(tilt) if tilt else float("nan"),
        "samples": len(samples),
    }))


if __name__ == "__main__":
    main()
