"""A hostile Zenoh peer that nobody configured: puts bad input on every key of a flock run
(PROTOCOL.md's keys, gateway/src/keys.rs) as fast as it is told to, until its time is up or
SIGTERM (or SIGINT) comes.

Usage: python3 zenoh_hostile.py ENDPOINT[,ENDPOINT...] RUN_ID SECONDS [options]
  SECONDS 0: until SIGTERM.
  --tls CA CERT KEY   speak TLS with that certificate (mutual TLS, as a gateway does)
  --rate N            puts per second, all keys together (default 3000); payloads over
                      64 KiB (up to 1 MiB) go out at most --big-rate a second on top
  --keys K1,K2        only on these key suffixes (state, learner/weights, ...)
  --read              also subscribe to flock/RUN/** and count what arrives from others
                      ("heard"). Its callback competes with the flood for Python's GIL and
                      drains slowly: on a run without access control that is a slow reader
                      (a gateway must drop for it, not wait). And it forges: acknowledgements
                      for the sender numbers it hears (a flock gateway's in transition
                      attachments, the followers' in learner/durable) that claim numbers no
                      sender gave (u64::MAX, 2^62): each must be refused and counted
  --impersonate       also put well-formed messages of the run's protocol with plausible
                      values (a final state, plausible transitions with and without a
                      gateway's number, a weights blob of the actor's shape, commands for
                      the steps of the run's first episodes, ...): what only TLS and access
                      control keep out; without it everything put must be refused by a reader
                      (that is what a run without TLS can be asked to survive)

What it puts, per key (each record of PROTOCOL.md, little-endian):
- random bytes of awkward lengths, 0 B to 1 MiB (a length that would decode gets a
  protocol field that is not the run's);
- the right record of another protocol version (0, 3, 5, 0xffffffff);
- numbers no sender reaches: attachments with seq u64::MAX, u64::MAX - 1, floor > seq, of
  the wrong length; records with sender/seq/floor/durable/expected/version u64::MAX;
- absurd values: NaN, infinities, |z| = 1e30, an action of 2, a positive reward of 1e30,
  follower ids 0 and 99, a test episode's transition, an observation width of 0, 11 or 47,
  a state slice of 100 UAVs, a final state of no seed family, a weights blob of NaN, of 7
  inputs or 2 outputs, of a length its header does not describe, of a layer count of 0 or
  9, of widths whose parameter count overflows; acknowledgements of senders nobody has.

At the end it prints one JSON object on stdout: {"puts": n, "errors": n, "bytes": n,
"seconds": s, "per_key": {key suffix: n}, "per_kind": {kind: n}, "matched": {key: whether
a subscriber showed}, "heard": {key suffix: messages of others it received (--read)}} (and
"open_error" if the session did not open). "ready" goes to stderr once the session is open
and subscribers showed on the keys both gateway sides take (learner/transition,
learner/weights), or --wait-matching seconds (default 5) passed; the flood starts then, for
SECONDS.
"""
import argparse
import json
import math
import os
import random
import signal
import struct
import sys
import time

import zenoh

PROTOCOL = 4
FAMILY_TRAIN, FAMILY_TEST = 1, 2
SHUTDOWN, EPISODE_END = 2, 8
U64 = (1 << 64) - 1
OTHER_PROTOCOLS = [0, 3, 5, 0xFFFFFFFF]
BIG = 64 * 1024
# A learner side's gateway subscribes to the one, a flock side's to the other.
MATCHED = ["learner/transition", "learner/weights"]
MIB = 1 << 20

# Key suffix -> one record's size (state and learner/durable: slices of records).
KEYS = {
    "state": 80,
    "leader/broadcast": 72,
    "follower/command": 64,
    "learner/transition": 448,
    "learner/weights": 72,
    "learner/metrics": 112,
    "learner/ack": 40,
    "learner/durable": 48,
}
# Where the record's u32 protocol field is (learner/ack has none).
PROTOCOL_AT = {k: 0 for k in KEYS}
PROTOCOL_AT["learner/ack"] = None


def tick(protocol=PROTOCOL, family=FAMILY_TRAIN, seed=0, episode=0, step=0, flags=0):
    return struct.pack("<IIQQII", protocol, family, seed, episode, step, flags)


def state(uav=0, x=0.0, y=0.0, psi=0.0, phi=0.0, airspeed=0.0, **t):
    return tick(**t) + struct.pack("<II5d", uav, 0, x, y, psi, phi, airspeed)


def broadcast(x=0.0, y=0.0, psi=0.0, phi=0.0, setpoint=0.0, **t):
    return tick(**t) + struct.pack("<5d", x, y, psi, phi, setpoint)


def command(uav=1, setpoint=0.0, action=0.0, version=0, **t):
    return tick(**t) + struct.pack("<IIddQ", uav, 0, setpoint, action, version)


def transition(follower=1, inputs=6, z=None, action=0.0, reward=-1.0, z_next=None, version=0,
               sender=0, seq=0, floor=0, **t):
    z = z if z is not None else [20.0, 5.0, 0.1, 0.0, 0.05, 0.0]
    z_next = z_next if z_next is not None else z

    def obs(v):
        v = list(v)[:46]
        return struct.pack("<46f", *(v + [0.0] * (46 - len(v))))

    return (tick(**t) + struct.pack("<II", follower, inputs) + obs(z) + struct.pack("<ff", action, reward)
            + obs(z_next) + struct.pack("<QQQQ", version, sender, seq, floor))


def fnv1a64(text):
    h = 0xCBF29CE484222325
    for b in text.encode():
        h = ((h ^ b) * 0x100000001B3) & U64
    return h


ACTIVATIONS = {0: "relu", 1: "tanh", 2: "identity"}


def weights_header(sizes, hidden=1, output=1, version=1, sigma=0.1, protocol=PROTOCOL, layers=None,
                   layout_hash=None):
    text = "sizes=%s;hidden=%s;output=%s" % (",".join(map(str, sizes)), ACTIVATIONS.get(hidden, "?"),
                                               ACTIVATIONS.get(output, "?"))
    padded = (list(sizes) + [0] * 8)[:8]
    return struct.pack("<IIQQd8III", protocol, len(sizes) if layers is None else layers, version,
                       fnv1a64(text) if layout_hash is None else layout_hash, sigma, *padded, hidden, output)


def params_of(sizes):
    return sum(o * (i + 1) for i, o in zip(sizes, sizes[1:]))


def weights(sizes, value=0.0, count=None, **h):
    n = params_of(sizes) if count is None else count
    return weights_header(sizes, **h) + struct.pack("<f", value) * n


def metrics(protocol=PROTOCOL, value=0.0, big=0):
    return struct.pack("<IIQIIQQQQQQQQdffff", protocol, 0, big, 29, 1, big, big, big, big, big, big, big, big,
                       value, value, value, value, value)


def ack(sender, processed, taken, expected, gap):
    return struct.pack("<5Q", sender, processed, taken, expected, gap)


def durable(follower=1, sender=1, durable=0, taken=0, expected=0, gap=0, protocol=PROTOCOL):
    return struct.pack("<IIQQQQQ", protocol, follower, sender, durable, taken, expected, gap)


def seq_header(sender, seq, floor):
    return struct.pack("<3Q", sender, seq, floor)


def fresh_sender():
    return random.getrandbits(64) | 1


def random_bytes(key, n):
    """n random bytes, with a protocol field that is not the run's where n would decode."""
    b = bytearray(os.urandom(n))
    at = PROTOCOL_AT[key]
    if at is not None and n >= at + 4 and struct.unpack_from("<I", b, at)[0] == PROTOCOL:
        struct.pack_into("<I", b, at, PROTOCOL + 1)
    return bytes(b)


def refusable_cases():
    """(key, kind, payload or a function making it, attachment or a function, or None)."""
    cases = []

    def add(key, kind, payload, attachment=None):
        cases.append((key, kind, payload, attachment))

    # Random bytes of awkward lengths on every key.
    for key, size in KEYS.items():
        lengths = {0, 1, 3, 7, 8, 23, 24, 25, size - 1, size, size + 1, 2 * size + 1, 3 * size, 4095, 4096, 65535,
                   65536, 65537, MIB - 1, MIB}
        for n in sorted(l for l in lengths if l >= 0):
            add(key, "random", random_bytes(key, n))
        # The right record of another protocol version.
        for p in OTHER_PROTOCOLS:
            rec = {
                "state": state(protocol=p, uav=1),
                "leader/broadcast": broadcast(protocol=p),
                "follower/command": command(protocol=p),
                "learner/transition": transition(protocol=p),
                "learner/weights": weights([6, 32, 1], protocol=p),
                "learner/metrics": metrics(protocol=p),
                "learner/durable": durable(protocol=p),
            }.get(key)
            if rec is not None:
                add(key, "protocol", rec)
    nan, inf = float("nan"), float("inf")
    # Transitions: numbers no sender reaches, bad attachments, absurd values.
    t = "learner/transition"
    for att in [seq_header(7, U64, U64), seq_header(7, U64, 0), seq_header(8, 5, 9), b"", b"\x00" * 23,
                b"\xff" * 25, os.urandom(1000)]:
        add(t, "attachment", transition(), att)
    # seq u64::MAX - 1 from floor 0 (a gap nobody fills) and as a new sender's first one.
    add(t, "huge_seq", transition(), seq_header(9, U64 - 1, 0))
    add(t, "huge_seq", transition(z=[nan] * 6), lambda: seq_header(fresh_sender(), U64 - 1, U64 - 1))
    absurd = [
        ("nan", dict(z=[nan, 5, 0, 0, 0, 0])),
        ("nan", dict(reward=nan)),
        ("inf", dict(z_next=[20, inf, 0, 0, 0, 0])),
        ("inf", dict(reward=-inf)),
        ("1e30", dict(z=[1e30, 5, 0, 0, 0, 0])),
        ("1e30", dict(z=[20, -1e30, 0, 0, 0, 0])),
        ("1e30", dict(z_next=[20, 5, 1e30, 0, 0, 0])),
        ("1e30", dict(reward=1e30)),
        ("range", dict(action=2.0)),
        ("range", dict(action=-1e30)),
        ("range", dict(z=[20, 5, 40.0, 0, 0, 0])),
        ("range", dict(reward=5.0)),
        ("follower", dict(follower=0)),
        ("follower", dict(follower=99)),
        ("follower", dict(follower=0xFFFFFFFF)),
        ("family", dict(family=FAMILY_TEST)),
        ("family", dict(family=7)),
        ("width", dict(inputs=0)),
        ("width", dict(inputs=47)),
        ("width", dict(inputs=11)),
        # A record numbered by a follower process nobody started: u64::MAX, floor > seq.
        ("record_numbers", dict(z=[1e30] * 6, sender=U64, seq=U64, floor=U64)),
        ("record_numbers", dict(z=[nan] * 6, sender=5, seq=3, floor=9)),
        ("record_numbers", dict(action=3.0, sender=6, seq=U64 - 1, floor=U64 - 1)),
    ]
    for kind, fields in absurd:
        rec = transition(**fields)
        # With a gateway's number: past the learner host's gateway, refused by the learner.
        add(t, kind, rec, lambda: (lambda s: seq_header(s, 0, 0))(fresh_sender()))
        add(t, kind, rec, seq_header(0xBAD, 0, 0))  # a sender's seq 0 again and again: duplicates
        # Without one: refused by the learner host's gateway (no --accept-unnumbered).
        add(t, kind, rec)
    # States: more UAVs than the run has, absurd values, an unknown family's final state.
    add("state", "oversize", b"".join(state(uav=i) for i in range(100)))
    add("state", "nan", state(uav=1, x=nan, y=inf))
    add("state", "1e30", state(uav=1, x=1e30, phi=-1e30))
    add("state", "family", state(uav=0, family=7, flags=SHUTDOWN))
    add("state", "huge", state(uav=0xFFFFFFFF, episode=U64, step=0xFFFFFFFF, seed=U64))
    add("leader/broadcast", "nan", broadcast(x=nan, setpoint=inf))
    add("leader/broadcast", "1e30", broadcast(setpoint=1e30, episode=U64))
    # Commands for no step of the run, of no UAV of it, of absurd values.
    for fields in [dict(uav=1, setpoint=nan, episode=10**12), dict(uav=99, setpoint=0.1), dict(uav=0xFFFFFFFF),
                   dict(uav=1, setpoint=1e30, episode=U64, step=0xFFFFFFFF, seed=U64),
                   dict(uav=2, setpoint=-inf, family=7, version=U64)]:
        add("follower/command", "absurd", command(**fields))
    # Weights blobs a follower must not fly.
    w = "learner/weights"
    add(w, "nan", weights([6, 32, 1], value=nan, version=U64))
    add(w, "inf", weights([6, 256, 256, 128, 1], hidden=0, value=inf, version=2))
    add(w, "width", weights([7, 32, 1], value=0.5, version=U64 - 1))
    add(w, "width", weights([6, 32, 2], value=0.5, version=U64 - 1))
    add(w, "length", weights([6, 32, 1], count=params_of([6, 32, 1]) - 1, version=U64))
    add(w, "length", weights([6, 32, 1], count=params_of([6, 32, 1]) + 1, version=U64))
    add(w, "length", weights_header([6, 256, 256, 128, 1], hidden=0, version=U64))
    add(w, "layers", weights([6, 32, 1], layers=0, count=10))
    add(w, "layers", weights([6, 32, 1], layers=9, count=10))
    add(w, "layout", weights([6, 32, 1], layout_hash=7, value=0.5, version=U64))
    add(w, "overflow", weights_header([0xFFFFFFFF, 0xFFFFFFFF, 1], version=U64))
    add(w, "activation", weights([6, 32, 1], hidden=9, value=0.5, version=U64))
    # Metrics and acknowledgements of no one, with numbers no one reaches.
    add("learner/metrics", "huge", metrics(value=nan, big=U64))
    for a in [ack(U64, U64, U64, U64, 1), ack(0, U64, U64, U64, 0), ack(1, U64 - 1, 0, 0, U64)]:
        add("learner/ack", "huge", a)
    add("learner/ack", "huge", lambda: ack(fresh_sender(), U64, U64, U64, 1))
    d = "learner/durable"
    add(d, "huge", durable(follower=1, sender=U64, durable=U64, taken=U64, expected=U64, gap=1))
    add(d, "huge", lambda: durable(follower=2, sender=fresh_sender(), durable=U64, expected=U64, gap=1))
    add(d, "huge", b"".join(durable(follower=k, sender=U64 - k, durable=U64) for k in range(2000)))
    add(d, "follower", durable(follower=0xFFFFFFFF, sender=3, durable=U64))
    return cases


def impersonating_cases():
    """Well-formed messages of the run's protocol, plausible values: only TLS keeps them out."""
    cases = []

    def add(key, kind, payload, attachment=None):
        cases.append((key, kind, payload, attachment))

    t = "learner/transition"
    add(t, "plausible", transition(episode=1000, step=29))
    add(t, "plausible", lambda: transition(episode=random.randrange(40), step=random.randrange(30),
                                           follower=random.choice([1, 2])),
        lambda: seq_header(fresh_sender(), 0, 0))
    add(t, "plausible", lambda: transition(follower=1, sender=fresh_sender(), episode=random.randrange(40),
                                           step=random.randrange(30)),
        lambda: seq_header(fresh_sender(), 0, 0))
    # The run's final state: a learner that took it would stop.
    add("state", "final", b"".join(state(uav=i, flags=SHUTDOWN | EPISODE_END, episode=3, step=30) for i in range(3)))
    add("leader/broadcast", "final", broadcast(flags=SHUTDOWN, episode=3, step=30))
    # Weights of the run's actor shape (and CACLA's) with versions no learner has reached.
    for sizes, hidden in [([6, 256, 256, 128, 1], 0), ([6, 32, 1], 1)]:
        add("learner/weights", "plausible", weights(sizes, hidden=hidden, value=0.01, version=1 << 40))
    # A command for each step of the run's first episodes (run seed 0).
    add("follower/command", "plausible", lambda: command(uav=random.choice([0, 1, 2]), setpoint=0.26,
                                                         episode=random.randrange(40), step=random.randrange(31)))
    add("learner/metrics", "plausible", metrics())
    add("learner/durable", "plausible", durable(follower=1, sender=12345, durable=10, taken=10, expected=10))
    add("learner/ack", "plausible", ack(12345, 10, 10, 10, 1))
    return cases


def forged_ack_cases(heard):
    """Acknowledgements for senders heard on the run, claiming what no sender numbered."""
    cases = []

    def pick(kind):
        return random.choice(sorted(heard[kind])) if heard[kind] else fresh_sender()

    for big in [U64, 1 << 62]:
        cases.append(("learner/ack", "forged", lambda big=big: ack(pick("gateway"), big, big, big, 1), None))
        cases.append(("learner/durable", "forged",
                      lambda big=big: durable(follower=1, sender=pick("follower"), durable=big, taken=big,
                                              expected=big), None))
        cases.append(("learner/durable", "forged",
                      lambda big=big: durable(follower=2, sender=pick("follower"), durable=big, taken=big,
                                              expected=big), None))
    return cases


def main():
    p = argparse.ArgumentParser()
    p.add_argument("endpoints")
    p.add_argument("run")
    p.add_argument("seconds", type=float)
    p.add_argument("--tls", nargs=3, metavar=("CA", "CERT", "KEY"))
    p.add_argument("--rate", type=float, default=3000.0)
    p.add_argument("--big-rate", type=float, default=4.0)
    p.add_argument("--impersonate", action="store_true")
    p.add_argument("--wait-matching", type=float, default=5.0)
    p.add_argument("--read", action="store_true")
    p.add_argument("--keys", help="only these key suffixes, comma-separated (default: every key of the run)")
    a = p.parse_args()

    stop = {"now": False}

    def on_signal(_sig, _frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps(a.endpoints.split(",")))
    # Keep trying endpoints that are not up yet (the hostile peer may start first).
    conf.insert_json5("connect/timeout_ms", "-1")
    conf.insert_json5("connect/exit_on_failure", "false")
    if a.tls:
        ca, cert, key = a.tls
        for k, v in [("root_ca_certificate", ca), ("connect_certificate", cert), ("connect_private_key", key),
                     ("listen_certificate", cert), ("listen_private_key", key)]:
            conf.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
        conf.insert_json5("transport/link/tls/verify_name_on_connect", "false")

    heard_senders = {"gateway": set(), "follower": set()}
    cases = refusable_cases() + (impersonating_cases() if a.impersonate else [])
    if a.read:
        cases += forged_ack_cases(heard_senders)
    if a.keys:
        cases = [c for c in cases if c[0] in a.keys.split(",")]
    small = [c for c in cases if callable(c[2]) or len(c[2]) <= BIG]
    big = [c for c in cases if not callable(c[2]) and len(c[2]) > BIG]
    out = {"puts": 0, "errors": 0, "bytes": 0, "seconds": 0.0, "per_key": {}, "per_kind": {}, "heard": {}}
    start = time.perf_counter()
    try:
        with zenoh.open(conf) as session:
            pubs = {
                k: session.declare_publisher(f"flock/{a.run}/{k}", allowed_destination=zenoh.Locality.REMOTE)
                for k in KEYS
            }
            # With --read, a reader of the run too: what reaches it from others, per key.
            prefix = f"flock/{a.run}/"

            def on_sample(sample):
                k = str(sample.key_expr)[len(prefix):]
                heard[k] = heard.get(k, 0) + 1
                # The sender numbers of the run, for forged acknowledgements.
                if k == "learner/transition" and sample.attachment is not None:
                    att = sample.attachment.to_bytes()
                    if len(att) == 24:
                        heard_senders["gateway"].add(struct.unpack_from("<Q", att, 0)[0])
                elif k == "learner/durable":
                    b = sample.payload.to_bytes()
                    for i in range(0, len(b) - len(b) % 48, 48):
                        heard_senders["follower"].add(struct.unpack_from("<Q", b, i + 8)[0])

            heard = out["heard"]
            if a.read:
                _reader = session.declare_subscriber(prefix + "**", on_sample, allowed_origin=zenoh.Locality.REMOTE)
            # Up to --wait-matching seconds for subscribers on both sides' keys (a gateway
            # that lets it in shows them; access control hides them), then the flood.
            waited = time.perf_counter() + a.wait_matching
            while not stop["now"] and time.perf_counter() < waited:
                if all(pubs[k].matching_status.matching for k in MATCHED):
                    break
                time.sleep(0.02)
            out["matched"] = {k: bool(pubs[k].matching_status.matching) for k in MATCHED}
            print("ready", file=sys.stderr, flush=True)
            start = time.perf_counter()
            end = start + a.seconds if a.seconds > 0 else math.inf
            n_small, n_big = 0, 0
            while not stop["now"] and time.perf_counter() < end:
                now = time.perf_counter() - start
                if n_big < now * a.big_rate and big:
                    case, n_big = big[n_big % len(big)], n_big + 1
                elif n_small < now * a.rate:
                    case, n_small = small[random.randrange(len(small))], n_small + 1
                else:
                    time.sleep(0.001)
                    continue
                key, kind, payload, attachment = case
                payload = payload() if callable(payload) else payload
                attachment = attachment() if callable(attachment) else attachment
                try:
                    if attachment is None:
                        pubs[key].put(payload)
                    else:
                        pubs[key].put(payload, attachment=attachment)
                    out["puts"] += 1
                    out["bytes"] += len(payload)
                    out["per_key"][key] = out["per_key"].get(key, 0) + 1
                    out["per_kind"][kind] = out["per_kind"].get(kind, 0) + 1
                except Exception:
                    out["errors"] += 1
    except Exception as e:
        out["open_error"] = str(e)
    out["seconds"] = round(time.perf_counter() - start, 3)
    print(json.dumps(out, sort_keys=True), flush=True)


if __name__ == "__main__":
    main()
