"""What PX4 itself logged during one `apm sitl` flight, read with pyulog.

    python px4_ulog.py FLIGHT_DIR

FLIGHT_DIR is one flight's folder of `apm sitl --out DIR` (it holds
`fly.tlog`, every MAVLink frame `apm fly` sent and received, and
`px4/log/*/*.ulg`, PX4's ULog). Prints one JSON object:

- `setpoints_px4`: the attitude setpoints in PX4's ULog while it was in
  OFFBOARD (`vehicle_attitude_setpoint`, which PX4's MAVLink receiver
  publishes from each SET_ATTITUDE_TARGET; the logger keeps one per 50 ms);
  `setpoints_matched`: how many of them equal, in order, a
  SET_ATTITUDE_TARGET `apm fly` sent (its .tlog, decoded by pymavlink): the
  quaternion (NED to FRD) and the thrust (`thrust_body[2] = -thrust`) to
  float32 rounding (1e-6); `setpoints_unmatched_tail`: how many of the
  unmatched ones come after the last matched (a killed `apm fly` loses
  the end of its .tlog, not yet written); `setpoint_q_max_diff`,
  `setpoint_thrust_max_diff`: the worst of the matched ones.
- `attitude_error_rms_deg`, `attitude_error_max_deg`: PX4's attitude
  (`vehicle_attitude`) against the attitude setpoint held at that time,
  the rotation angle between them, over OFFBOARD.
- `nav_states`: PX4's navigation state over the run, `[t_s, nav_state]` at
  each change (t from the ULog's start; 14 OFFBOARD, 18 AUTO_LAND, 4
  AUTO_LOITER).
- `offboard_last_s`: the last sign of the setpoint stream in the log: the
  later of the last `offboard_control_mode` (logged at 10 Hz) and the last
  OFFBOARD attitude setpoint (20 Hz), so the stream ended at or after it
  and `left_offboard_s - offboard_last_s` bounds the failsafe's delay from
  above; `left_offboard_s`: when PX4 left OFFBOARD,
  and `left_offboard_to`: for which state; `failsafe`: whether PX4's
  failsafe flag was set when it did.
- `landed_s`: the first `vehicle_land_detected.landed` after leaving
  OFFBOARD; `ground_truth_final_z_m`: SIH's true height at the log's end
  above the lowest it was in the log (0 when it ends on the ground;
  `vehicle_local_position_groundtruth`, up).
- `tilt_error_rms_deg`, `tilt_error_max_deg`: the same as the attitude
  error, for the body z axes alone (the thrust direction; a yaw step does
  not count).
- `telemetry_hz`: the rate of ATTITUDE_QUATERNION, LOCAL_POSITION_NED and
  HIGHRES_IMU from PX4 in `apm fly`'s .tlog, by their own time stamps,
  over the middle half of the flight (`apm fly` asks for 100, 100 and
  200 Hz; PX4 v1.16's onboard defaults are 50, 30 and 50).
- `cpu_load_max`, `cpu_overload_s`: PX4's own account of its CPU over
  OFFBOARD (`cpuload.load`, logged at 2 Hz: on POSIX the process's CPU
  time over the wall time, so above 1 on two cores), the largest and the
  time at 0.9 or more (each sample counts until the next). Flights on an
  unloaded machine stay at 0.22-0.70, three instances side by side
  included; on some flights on these shared 2-core machines PX4's load
  rises to 1.0-1.3 for seconds at a time, it loses IMU samples, its
  attitude stops following the setpoints (tilt error up to 69°) and its
  motors saturate, whatever the controller. `cpu_overload_s` of 1 s or
  more marks a flight on which PX4 could not keep up.
"""

import glob
import json
import math
import os
import sys

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pyulog import ULog  # noqa: E402

NAV_OFFBOARD = 14
TOLERANCE = 1e-6
OVERLOAD = 0.9


STREAMS = {
    "ATTITUDE_QUATERNION": lambda m: m.time_boot_ms * 1000,
    "LOCAL_POSITION_NED": lambda m: m.time_boot_ms * 1000,
    "HIGHRES_IMU": lambda m: m.time_usec,
}


def read_tlog(tlog):
    """One pass over `apm fly`'s .tlog: the SET_ATTITUDE_TARGETs it sent
    (which PX4 received), and PX4's rate of each telemetry stream, by the
    messages' own time stamps over the middle half of the flight."""
    log = mavutil.mavlink_connection(tlog, dialect="common")
    sent = []
    stamps = {name: [] for name in STREAMS}
    while True:
        msg = log.recv_match(type=["SET_ATTITUDE_TARGET", *STREAMS])
        if msg is None:
            break
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            sent.append((list(msg.q), msg.thrust))
        elif msg.get_srcComponent() == 1:
            stamps[kind].append(STREAMS[kind](msg))
    rates = {}
    for name, t in stamps.items():
        mid = t[len(t) // 4:3 * len(t) // 4]
        span = (mid[-1] - mid[0]) * 1e-6 if len(mid) > 1 else 0.0
        rates[name] = (len(mid) - 1) / span if span > 0 else None
    return sent, rates


def series(ulog, name):
    try:
        return ulog.get_dataset(name).data
    except (KeyError, IndexError, ValueError):
        return None


def body_z(q):
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def tilt_angle_deg(a, b):
    dot = sum(x * y for x, y in zip(body_z(a), body_z(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, dot))))


def quat_angle_deg(a, b):
    dot = abs(sum(x * y for x, y in zip(a, b)))
    return math.degrees(2.0 * math.acos(min(1.0, dot)))


def main(flight_dir):
    ulogs = sorted(glob.glob(os.path.join(flight_dir, "px4", "log", "*", "*.ulg")))
    if not ulogs:
        sys.exit(f"px4_ulog: no ULog under {flight_dir}/px4/log/")
    ulog = ULog(ulogs[-1])
    t_start = ulog.start_timestamp
    rel = lambda t: (int(t) - t_start) / 1e6  # noqa: E731

    status = series(ulog, "vehicle_status")
    nav = list(zip(status["timestamp"], status["nav_state"], status["failsafe"]))
    changes = []
    for t, n, _ in nav:
        if not changes or changes[-1][1] != int(n):
            changes.append((rel(t), int(n)))
    offboard = []  # [t0, t1) in ULog µs
    entered = None
    for t, n, _ in nav:
        if n == NAV_OFFBOARD and entered is None:
            entered = t
        elif n != NAV_OFFBOARD and entered is not None:
            offboard.append((entered, t))
            entered = None
    if entered is not None:
        offboard.append((entered, float("inf")))
    in_offboard = lambda t: any(a <= t < b for a, b in offboard)  # noqa: E731

    att_sp = series(ulog, "vehicle_attitude_setpoint")
    px4_sp = []
    for i, t in enumerate(att_sp["timestamp"]):
        if in_offboard(t):
            q = [float(att_sp[f"q_d[{k}]"][i]) for k in range(4)]
            px4_sp.append((t, q, -float(att_sp["thrust_body[2]"][i])))
    sent, rates = read_tlog(os.path.join(flight_dir, "fly.tlog"))
    matched, j, q_diff, u_diff = 0, 0, 0.0, 0.0
    last_matched = -1
    for i, (_, q, u) in enumerate(px4_sp):
        k = j
        while k < len(sent):
            sq, su = sent[k]
            dq = max(abs(a - b) for a, b in zip(q, sq))
            if dq <= TOLERANCE and abs(u - su) <= TOLERANCE:
                matched += 1
                last_matched = i
                q_diff, u_diff = max(q_diff, dq), max(u_diff, abs(u - su))
                j = k
                break
            k += 1

    att = series(ulog, "vehicle_attitude")
    errors, tilts = [], []
    s = 0
    for i, t in enumerate(att["timestamp"]):
        if not in_offboard(t):
            continue
        while s + 1 < len(px4_sp) and px4_sp[s + 1][0] <= t:
            s += 1
        if px4_sp and px4_sp[s][0] <= t:
            q = [float(att[f"q[{k}]"][i]) for k in range(4)]
            errors.append(quat_angle_deg(q, px4_sp[s][1]))
            tilts.append(tilt_angle_deg(q, px4_sp[s][1]))

    ocm = series(ulog, "offboard_control_mode")
    last = [int(ocm["timestamp"][-1])] if ocm is not None else []
    last += [int(px4_sp[-1][0])] if px4_sp else []
    offboard_last = rel(max(last)) if last else None
    left, left_to, failsafe = None, None, None
    if offboard and offboard[0][1] != float("inf"):
        t_left = offboard[0][1]
        left = rel(t_left)
        for t, n, fs in nav:
            if t == t_left:
                left_to, failsafe = int(n), bool(fs)
    landed = None
    land = series(ulog, "vehicle_land_detected")
    if left is not None and land is not None:
        for t, flag in zip(land["timestamp"], land["landed"]):
            if rel(t) >= left and flag:
                landed = rel(t)
                break
    truth = series(ulog, "vehicle_local_position_groundtruth")
    # Height (up) at the end above the lowest point of the log: 0 on the
    # ground, whatever the frame's origin (SIH's ground-truth origin is not
    # where the vehicle stood at the log's start: up to 0.2 m off).
    final_z = float(max(truth["z"])) - float(truth["z"][-1]) if truth is not None else None
    load = series(ulog, "cpuload")
    loads = []  # (load, how long it held), over OFFBOARD
    if load is not None:
        ts = [int(t) for t in load["timestamp"]]
        for i, t in enumerate(ts):
            if in_offboard(t):
                held = (ts[i + 1] - t) / 1e6 if i + 1 < len(ts) else 0.5
                loads.append((float(load["load"][i]), held))
    rms = lambda v: math.sqrt(sum(e * e for e in v) / len(v)) if v else None  # noqa: E731
    print(json.dumps({
        "ulog": ulogs[-1],
        "setpoints_sent": len(sent),
        "setpoints_px4": len(px4_sp),
        "setpoints_matched": matched,
        "setpoints_unmatched_tail": len(px4_sp) - 1 - last_matched,
        "setpoint_q_max_diff": q_diff,
        "setpoint_thrust_max_diff": u_diff,
        "attitude_error_rms_deg": rms(errors),
        "attitude_error_max_deg": max(errors) if errors else None,
        "tilt_error_rms_deg": rms(tilts),
        "tilt_error_max_deg": max(tilts) if tilts else None,
        "nav_states": changes,
        "offboard_last_s": offboard_last,
        "left_offboard_s": left,
        "left_offboard_to": left_to,
        "failsafe": failsafe,
        "landed_s": landed,
        "ground_truth_final_z_m": final_z,
        "cpu_load_max": max(x for x, _ in loads) if loads else None,
        "cpu_overload_s": sum(h for x, h in loads if x >= OVERLOAD),
        "telemetry_hz": rates,
    }))


if __name__ == "__main__":
    main(sys.argv[1])
