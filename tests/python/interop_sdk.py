"""Drives a flinch-sim pty with the official ROBOTIS Python SDK (dynamixel-sdk, pinned in
requirements.txt): ping every servo, torque on, Sync Write the goals the caller chose, then read
the servos back three ways (Sync Read, Fast Sync Read, and Read of each Goal Position) until the
present positions reach the goals. Any communication failure or non-zero error byte in a status
packet (ping, torque write, reads) ends the script with a message and a non-zero exit.
Prints one JSON object, including which dynamixel_sdk it imported (version and path).

usage: interop_sdk.py PTY_PATH BAUD ID:GOAL[,ID:GOAL...]
"""
import importlib.metadata
import json
import sys
import time

import dynamixel_sdk
from dynamixel_sdk import BROADCAST_ID, COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

ADDR_TORQUE_ENABLE = 64
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_POSITION = 132


def signed(data):
    return int.from_bytes(bytes(data), "little", signed=True)


def check(ph, what, result, error):
    if result != COMM_SUCCESS:
        sys.exit(f"{what}: {ph.getTxRxResult(result)}")
    if error != 0:
        sys.exit(f"{what}: error byte 0x{error:02X} ({ph.getRxPacketError(error)})")


def sync_read(port, ph, gsr, ids):
    """Sync Read, keeping each status packet's error byte (GroupSyncRead drops it)."""
    check(ph, "sync read request", gsr.txPacket(), 0)
    present = {}
    for i in ids:
        data, result, error = ph.readRx(port, i, 4)
        check(ph, f"sync read of servo {i}", result, error)
        present[i] = signed(data)
    return present


def fast_sync_read(port, ph, gsr, ids):
    """Fast Sync Read, checking every servo's error byte in the one status packet."""
    check(ph, "fast sync read request", gsr.fastSyncReadTxPacket(), 0)
    raw, result, error = ph.fastSyncReadRx(port, BROADCAST_ID, (4 + 4) * len(ids))
    check(ph, "fast sync read", result, error)
    raw = bytearray(raw)
    present = {}
    for k in range(len(ids)):
        at = k * 8  # error, id, 4 data bytes, CRC
        err, i = raw[at], raw[at + 1]
        check(ph, f"fast sync read of servo {i}", COMM_SUCCESS, err)
        present[i] = signed(raw[at + 2 : at + 6])
    if sorted(present) != sorted(ids):
        sys.exit(f"fast sync read answered for {sorted(present)}, asked {sorted(ids)}")
    return present


def main():
    path, baud = sys.argv[1], int(sys.argv[2])
    goals = {int(i): int(g) for i, g in (p.split(":") for p in sys.argv[3].split(","))}
    ids = list(goals)
    port = PortHandler(path)
    if not port.openPort():
        sys.exit(f"cannot open {path}")
    if not port.setBaudRate(baud):  # the SDK reopens the port here
        sys.exit(f"cannot set {baud} baud")
    ph = PacketHandler(2.0)
    out = {
        "sdk": {"version": importlib.metadata.version("dynamixel-sdk"), "path": dynamixel_sdk.__file__},
        "models": {},
        "start": {},
        "goals_read": {},
    }
    for i in ids:
        model, result, error = ph.ping(port, i)
        check(ph, f"ping {i}", result, error)
        out["models"][i] = model
        result, error = ph.write1ByteTxRx(port, i, ADDR_TORQUE_ENABLE, 1)
        check(ph, f"torque on {i}", result, error)
    gsr = GroupSyncRead(port, ph, ADDR_PRESENT_POSITION, 4)
    for i in ids:
        gsr.addParam(i)
    out["start"] = sync_read(port, ph, gsr, ids)

    gsw = GroupSyncWrite(port, ph, ADDR_GOAL_POSITION, 4)
    for i, g in goals.items():
        gsw.addParam(i, list(g.to_bytes(4, "little", signed=True)))
    if gsw.txPacket() != COMM_SUCCESS:
        sys.exit("sync write failed")
    for i in ids:
        value, result, error = ph.read4ByteTxRx(port, i, ADDR_GOAL_POSITION)
        check(ph, f"read goal of servo {i}", result, error)
        out["goals_read"][i] = value

    for mode, read in (("sync_read", sync_read), ("fast_sync_read", fast_sync_read)):
        deadline = time.monotonic() + 10.0
        while True:
            present = read(port, ph, gsr, ids)
            if all(abs(present[i] - goals[i]) <= 1 for i in ids):
                out[mode] = present
                break
            if time.monotonic() > deadline:
                sys.exit(f"{mode}: positions {present} did not reach the goals {goals}")
            time.sleep(0.02)
    port.closePort()
    print(json.dumps(out))


main()
