"""An intruder: tries to put transitions into a flock run over Zenoh for a while.

Usage: python3 zenoh_inject.py ENDPOINT RUN_ID SECONDS [CA CERT KEY]
With CA/CERT/KEY it speaks TLS with that certificate. Prints {"puts": n, "errors": m}.
"""
import json
import struct
import sys
import time

import zenoh


def transition():
    # An episode end (step 29) of an episode the run never flies: the learner would count it.
    # Protocol 4 (messages::PROTOCOL_VERSION): a well-formed message, refused only for who sent it.
    # SPEC.md's 6 observation values, then zeros up to the record's 46 (PROTOCOL.md).
    # sender 0: not numbered (a third party's; PROTOCOL.md).
    tick = struct.pack("<IIQQII", 4, 1, 0, 1000, 29, 0)
    z = struct.pack("<46f", 50.0, *([0.0] * 45))
    numbers = struct.pack("<QQQ", 0, 0, 0)  # sender, seq, floor
    return tick + struct.pack("<II", 1, 6) + z + struct.pack("<ff", 0.5, -1.0) + z + struct.pack("<Q", 0) + numbers


def main(endpoint, run, seconds, tls):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    if tls:
        ca, cert, key = tls
        for k, v in [("root_ca_certificate", ca), ("connect_certificate", cert), ("connect_private_key", key),
                     ("listen_certificate", cert), ("listen_private_key", key)]:
            conf.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
        conf.insert_json5("transport/link/tls/verify_name_on_connect", "false")
    out = {"puts": 0, "errors": 0}
    payload = transition()
    assert len(payload) == 448
    try:
        with zenoh.open(conf) as session:
            pub = session.declare_publisher(f"flock/{run}/learner/transition")
            end = time.time() + seconds
            while time.time() < end:
                try:
                    pub.put(payload)
                    out["puts"] += 1
                except Exception:
                    out["errors"] += 1
                time.sleep(0.002)
    except Exception as e:
        out["open_error"] = str(e)
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    a = sys.argv[1:]
    main(a[0], a[1], float(a[2]), a[3:6] if len(a) >= 6 else None)
