"""An autopilot, as pymavlink (an implementation independent of the Rust
one) signs it, for `apm fly --signing-key`: HEARTBEAT at 1 Hz and
ATTITUDE_QUATERNION, LOCAL_POSITION_NED and HIGHRES_IMU at 50 Hz, every
frame signed with the key (pymavlink's `setup_signing`), from system 1,
component 1. It verifies what `apm fly` sends back with the same key.

After a second it also sends, spread over the rest of the run, frames that
`apm fly` must drop: WRONG frames signed with another key, REPLAY frames
it sent (and apm accepted) before, sent again byte for byte, and UNSIGNED
unsigned frames; all from system 1, component 1.

    python signing_peer.py URL KEYFILE [--seconds S] [--wrong N]
        [--replay N] [--unsigned N]

Prints one JSON object: what it sent (good frames, and each kind of bad
one) and what it received from `apm fly` (messages by type, how many were
signed, pymavlink's signature counters).
"""

import argparse
import json
import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink


def read_key(path):
    raw = open(path, "rb").read()
    if len(raw) == 32:
        return raw
    return bytes.fromhex(raw.decode().strip())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("keyfile")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--wrong", type=int, default=0)
    ap.add_argument("--replay", type=int, default=0)
    ap.add_argument("--unsigned", type=int, default=0)
    args = ap.parse_args()
    key = read_key(args.keyfile)

    m = mavutil.mavlink_connection(
        args.url, source_system=1, source_component=1, dialect="common"
    )
    m.setup_signing(key, sign_outgoing=True, link_id=0)

    # The forgers: the same sender ids, another key or none.
    wrong = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    wrong.signing.secret_key = bytes(b ^ 0xFF for b in key)
    wrong.signing.sign_outgoing = True
    wrong.signing.link_id = 0
    plain = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    sent = {"good": 0, "wrong": 0, "replay": 0, "unsigned": 0}
    history = []

    def send_good(msg):
        buf = msg.pack(m.mav)
        m.mav.seq = (m.mav.seq + 1) % 256
        m.write(buf)
        history.append(buf)
        sent["good"] += 1

    def send_bad(kind, buf):
        m.write(buf)
        sent[kind] += 1

    received = {}
    signed = 0

    def drain():
        nonlocal signed
        while True:
            msg = m.recv_match(blocking=False)
            if msg is None:
                return
            t = msg.get_type()
            received[t] = received.get(t, 0) + 1
            if getattr(msg, "_signed", False):
                signed += 1

    start = time.monotonic()
    period = 0.02
    tick = 0
    # The bad frames, interleaved: wrong, replay, unsigned, wrong, ...
    bad = []
    for i in range(max(args.wrong, args.replay, args.unsigned)):
        for kind, n in (("wrong", args.wrong), ("replay", args.replay),
                        ("unsigned", args.unsigned)):
            if i < n:
                bad.append(kind)
    bad_total = len(bad)
    bad_sent = 0
    # The bad frames go out between 1 s and the end, evenly.
    bad_window = max(args.seconds - 1.5, 0.1)
    while True:
        now = time.monotonic() - start
        if now >= args.seconds:
            break
        boot_ms = int(now * 1000) + 1000
        if tick % 50 == 0:
            send_good(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_QUADROTOR,
                    mavlink.MAV_AUTOPILOT_PX4,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    0,
                    mavlink.MAV_STATE_ACTIVE,
                    3,
                )
            )
        send_good(
            mavlink.MAVLink_attitude_quaternion_message(
                boot_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            )
        )
        send_good(
            mavlink.MAVLink_local_position_ned_message(
                boot_ms, 0.0, 0.0, -1.5, 0.0, 0.0, 0.0
            )
        )
        send_good(
            mavlink.MAVLink_highres_imu_message(
                boot_ms * 1000, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0,
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0b111111,
            )
        )
        # How many bad frames should be out by now.
        due = 0
        if now >= 1.0:
            due = min(bad_total, int(bad_total * (now - 1.0) / bad_window) + 1)
        while bad_sent < due:
            kind = bad[bad_sent]
            if kind == "replay":
                # An old frame of ours, which apm accepted: byte for byte.
                send_bad(kind, history[len(history) // 2])
            else:
                msg = mavlink.MAVLink_attitude_quaternion_message(
                    boot_ms, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0
                )
                # A forger's timestamp newer than any of ours: only the
                # signature gives it away.
                wrong.signing.timestamp = m.mav.signing.timestamp + 1000
                send_bad(kind, msg.pack(wrong if kind == "wrong" else plain))
            bad_sent += 1
        drain()
        tick += 1
        time.sleep(max(0.0, start + tick * period - time.monotonic()))
    # What apm sent until now.
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        drain()
        time.sleep(0.01)
    s = m.mav.signing
    print(
        json.dumps(
            {
                "sent": sent,
                "received": received,
                "received_signed": signed,
                "goodsig": s.goodsig_count,
                "badsig": s.badsig_count,
                "unsigned": s.unsigned_count,
                "reject": s.reject_count,
            }
        )
    )


if __name__ == "__main__":
    main()
