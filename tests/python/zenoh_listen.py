"""Subscribes to a flock run over Zenoh with the `eclipse-zenoh` package and decodes the
leader broadcast and one follower's state from PROTOCOL.md's tables alone (struct).

Usage: python3 zenoh_listen.py ENDPOINT RUN_ID FOLLOWER SECONDS
Prints one JSON object: how many broadcasts and states came, and the last of each decoded.
"""
import json
import struct
import sys
import threading
import time

import zenoh

TICK = "<IIQQII"  # protocol, family, seed, episode, step, flags (32 bytes)
BROADCAST = TICK + "5d"  # x, y, psi, phi, setpoint (72 bytes)
STATE = TICK + "II5d"  # uav, pad, x, y, psi, phi, airspeed (80 bytes)


def main(endpoint, run, follower, seconds):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    out = {"broadcasts": 0, "states": 0, "bad": 0, "last_broadcast": None, "last_follower_state": None}
    lock = threading.Lock()

    def on_broadcast(sample):
        b = bytes(sample.payload.to_bytes())
        with lock:
            if len(b) != struct.calcsize(BROADCAST):
                out["bad"] += 1
                return
            v = struct.unpack(BROADCAST, b)
            out["broadcasts"] += 1
            out["last_broadcast"] = {"protocol": v[0], "episode": v[3], "step": v[4], "x": v[6], "y": v[7],
                                     "psi": v[8], "phi": v[9], "setpoint": v[10]}

    def on_state(sample):
        b = bytes(sample.payload.to_bytes())
        size = struct.calcsize(STATE)
        with lock:
            if len(b) % size != 0:
                out["bad"] += 1
                return
            out["states"] += 1
            for k in range(len(b) // size):
                v = struct.unpack(STATE, b[k * size:(k + 1) * size])
                if v[6] == follower:
                    out["last_follower_state"] = {"protocol": v[0], "episode": v[3], "step": v[4], "uav": v[6],
                                                  "x": v[8], "y": v[9], "psi": v[10], "phi": v[11]}

    with zenoh.open(conf) as session:
        subs = [session.declare_subscriber(f"flock/{run}/leader/broadcast", on_broadcast),
                session.declare_subscriber(f"flock/{run}/state", on_state)]
        print("ready", file=sys.stderr, flush=True)
        time.sleep(seconds)
        with lock:
            print(json.dumps(out), flush=True)
        for s in subs:
            s.undeclare()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
