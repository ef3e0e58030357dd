"""Drives a flinch-sim pty with the official ROBOTIS Python SDK (dynamixel-sdk, pinned in
requirements.txt): ping every servo, Sync Write goals, then Sync Read and Fast Sync Read the
present positions until they reach the goals. Prints one JSON object; exits non-zero on failure.

usage: interop_sdk.py PTY_PATH BAUD ID[,ID...]
"""
import json
import sys
import time

from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

ADDR_TORQUE_ENABLE = 64
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_POSITION = 132


def main():
    path, baud, ids = sys.argv[1], int(sys.argv[2]), [int(i) for i in sys.argv[3].split(",")]
    port = PortHandler(path)
    if not port.openPort():
        sys.exit(f"cannot open {path}")
    if not port.setBaudRate(baud):  # the SDK reopens the port here
        sys.exit(f"cannot set {baud} baud")
    ph = PacketHandler(2.0)
    out = {"models": {}, "sync_read": {}, "fast_sync_read": {}}
    for i in ids:
        model, result, error = ph.ping(port, i)
        if result != COMM_SUCCESS:
            sys.exit(f"ping {i}: {ph.getTxRxResult(result)}")
        out["models"][i] = model
        result, error = ph.write1ByteTxRx(port, i, ADDR_TORQUE_ENABLE, 1)
        if result != COMM_SUCCESS or error != 0:
            sys.exit(f"torque on {i}: {ph.getTxRxResult(result)} {ph.getRxPacketError(error)}")

    goals = {i: 2048 + 40 * ((k % 5) - 2) for k, i in enumerate(ids)}
    gsw = GroupSyncWrite(port, ph, ADDR_GOAL_POSITION, 4)
    for i, g in goals.items():
        gsw.addParam(i, list(g.to_bytes(4, "little")))
    if gsw.txPacket() != COMM_SUCCESS:
        sys.exit("sync write failed")
    out["goals"] = goals

    for mode in ("sync_read", "fast_sync_read"):
        gsr = GroupSyncRead(port, ph, ADDR_PRESENT_POSITION, 4)
        for i in ids:
            gsr.addParam(i)
        deadline = time.monotonic() + 10.0
        while True:
            result = gsr.txRxPacket() if mode == "sync_read" else gsr.fastSyncRead()
            if result == COMM_SUCCESS:
                present = {i: gsr.getData(i, ADDR_PRESENT_POSITION, 4) for i in ids}
                if all(abs(present[i] - goals[i]) <= 1 for i in ids):
                    out[mode] = present
                    break
            if time.monotonic() > deadline:
                sys.exit(f"{mode}: positions did not reach the goals ({ph.getTxRxResult(result)})")
            time.sleep(0.02)
    port.closePort()
    print(json.dumps(out))


main()
