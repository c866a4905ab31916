"""A Zenoh router nobody here wrote (the `eclipse-zenoh` package in router mode), for the
test where both gateways join a run as clients of a router.

Usage: python3 zenoh_router.py ENDPOINT
Prints "ready" on stderr once it listens; runs until its standard input closes.
"""
import json
import sys

import zenoh


def main(endpoint):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf):
        print("ready", file=sys.stderr, flush=True)
        sys.stdin.read()


if __name__ == "__main__":
    main(sys.argv[1])
