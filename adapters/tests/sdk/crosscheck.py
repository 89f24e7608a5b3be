"""ROBOTIS's own Python SDK (PyPI `dynamixel-sdk`, an implementation
independent of this crate and of `dynamixel2`) talking to the emulated bus.

Usage: crosscheck.py PORT BAUD. Runs a fixed exchange with servos 1-3 and
prints one JSON object with what the SDK saw; the Rust test
`adapters/tests/dynamixel_sdk.rs` checks it against the emulator's state.
"""

import json
import sys

import dynamixel_sdk as sdk

TORQUE_ENABLE = 64
OPERATING_MODE = 11
GOAL_CURRENT = 102
GOAL_POSITION = 116
PRESENT_CURRENT = 126
PRESENT_POSITION = 132
IDS = (1, 2, 3)


def check(packet, what, result, error):
    return {"what": what, "comm": result, "error": error, "text": packet.getTxRxResult(result)}


def main():
    port_name, baud = sys.argv[1], int(sys.argv[2])
    port = sdk.PortHandler(port_name)
    packet = sdk.PacketHandler(2.0)
    if not port.openPort() or not port.setBaudRate(baud):
        print(json.dumps({"open": False}))
        return 1
    out = {"open": True, "steps": []}

    models = {}
    for dxl_id in IDS:
        model, result, error = packet.ping(port, dxl_id)
        out["steps"].append(check(packet, f"ping {dxl_id}", result, error))
        models[dxl_id] = model
    out["models"] = models

    for address, value in ((TORQUE_ENABLE, 0), (OPERATING_MODE, 5), (TORQUE_ENABLE, 1)):
        for dxl_id in IDS:
            result, error = packet.write1ByteTxRx(port, dxl_id, address, value)
            out["steps"].append(check(packet, f"write {address}={value} to {dxl_id}", result, error))

    # Operating Mode with torque on: the servo refuses (access error).
    result, error = packet.write1ByteTxRx(port, 1, OPERATING_MODE, 3)
    out["mode_with_torque_on"] = {"comm": result, "error": error}

    goals = {1: 2100, 2: 1990, 3: 2500}
    caps = {1: 35, 2: 89, 3: 120}
    positions = sdk.GroupSyncWrite(port, packet, GOAL_POSITION, 4)
    currents = sdk.GroupSyncWrite(port, packet, GOAL_CURRENT, 2)
    for dxl_id in IDS:
        positions.addParam(dxl_id, list(goals[dxl_id].to_bytes(4, "little")))
        currents.addParam(dxl_id, list(caps[dxl_id].to_bytes(2, "little")))
    out["sync_write_position"] = positions.txPacket()
    out["sync_write_current"] = currents.txPacket()

    readback = {}
    for dxl_id in IDS:
        value, result, error = packet.read4ByteTxRx(port, dxl_id, GOAL_POSITION)
        out["steps"].append(check(packet, f"read goal position of {dxl_id}", result, error))
        readback[dxl_id] = value
    out["goal_positions"] = readback

    reader = sdk.GroupSyncRead(port, packet, PRESENT_CURRENT, 2)
    for dxl_id in IDS:
        reader.addParam(dxl_id)
    out["sync_read"] = reader.txRxPacket()
    present = {}
    for dxl_id in IDS:
        raw = reader.getData(dxl_id, PRESENT_CURRENT, 2)
        present[dxl_id] = raw - 0x10000 if raw >= 0x8000 else raw
    out["present_currents"] = present

    positions_now = {}
    for dxl_id in IDS:
        value, result, error = packet.read4ByteTxRx(port, dxl_id, PRESENT_POSITION)
        out["steps"].append(check(packet, f"read present position of {dxl_id}", result, error))
        positions_now[dxl_id] = value - (1 << 32) if value >= 1 << 31 else value
    out["present_positions"] = positions_now

    # Goal Position 0xFFFDFFFF (-131073 counts) is FF FF FD FF on the wire:
    # stuffed in the READ's status (this SDK version sends the WRITE
    # unstuffed, see dynamixel_sdk.rs).
    result, error = packet.write4ByteTxRx(port, 2, GOAL_POSITION, 0xFFFDFFFF)
    out["steps"].append(check(packet, "write stuffed goal to 2", result, error))
    value, result, error = packet.read4ByteTxRx(port, 2, GOAL_POSITION)
    out["steps"].append(check(packet, "read stuffed goal of 2", result, error))
    out["stuffed_readback"] = value

    # A servo that is not on the bus times out.
    _, result, _ = packet.ping(port, 7)
    out["absent_ping"] = result

    port.closePort()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
