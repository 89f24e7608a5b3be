"""Decodes a .tlog with pymavlink (an implementation independent of the
Rust one) and prints its messages as one JSON array: each message's fields,
its type, sender, and log timestamp in microseconds since the UNIX epoch.
Usage: decode_tlog.py FILE.tlog"""
import json
import os
import sys

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402


def main(path):
    log = mavutil.mavlink_connection(path, dialect="common")
    out = []
    while True:
        msg = log.recv_msg()
        if msg is None:
            break
        d = msg.to_dict()
        d["msg_type"] = msg.get_type()
        d["src_system"] = msg.get_srcSystem()
        d["src_component"] = msg.get_srcComponent()
        d["timestamp_us"] = round(msg._timestamp * 1e6)
        out.append(d)
    json.dump(out, sys.stdout, default=str)


if __name__ == "__main__":
    main(sys.argv[1])
