"""Watches a flock live view as a Foxglove WebSocket client would, with the `websockets`
package (PyPI) speaking Foxglove's WebSocket protocol (foxglove.websocket.v1), and
`mcap-protobuf-support` to decode the protobuf channels from the schemas advertised.

Connects (retrying until the server is up), subscribes to every channel it advertises,
decodes every message (JSON or protobuf), and when the server goes away prints one JSON
object: the channels (topic, encoding, schema), messages per topic, decoding failures, and
for every /uav/<id>/state the (episode, step) pairs seen. With --stall it subscribes and
then reads nothing more (a stalled client) until the server closes; with --garbage it first
sends what no server understands (text that is not JSON once, an unknown op twice, an
unknown binary opcode three times, subscriptions to four channels nobody advertised), then
watches as usual; what it sent is in its output ("garbage_sent").
Usage: python3 live_client.py ws://HOST:PORT [--connect-timeout S] [--stall] [--garbage]
"""
import asyncio
import base64
import json
import struct
import sys

import websockets
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

SUBPROTOCOL = "foxglove.websocket.v1"  # Foxglove's published protocol (channel advertisements with inline schemas)

# What --garbage sends, by the live summary's names for it.
GARBAGE = {"not_json": 1, "unknown_op": 2, "unknown_binary_opcode": 3, "unknown_channel_subscriptions": 4}


async def connect(url, timeout):
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        try:
            return await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
        except (OSError, websockets.exceptions.InvalidHandshake):
            if loop.time() > deadline:
                raise
            await asyncio.sleep(0.05)


async def watch(url, timeout, stall, garbage):
    ws = await connect(url, timeout)
    if garbage:
        for _ in range(GARBAGE["not_json"]):
            await ws.send("this is not JSON")
        for _ in range(GARBAGE["unknown_op"]):
            await ws.send(json.dumps({"op": "noSuchOp"}))
        for _ in range(GARBAGE["unknown_binary_opcode"]):
            await ws.send(bytes([0xEE, 1, 2, 3]))
        unknown = [{"id": 999990 + k, "channelId": 424240 + k} for k in range(GARBAGE["unknown_channel_subscriptions"])]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": unknown}))
    factory = DecoderFactory()
    channels = {}  # channel id -> advertisement
    subs = {}  # subscription id -> channel id
    decoders = {}
    counts, bad, states, ops = {}, [], {}, {}
    next_sub = 1
    try:
        async for raw in ws:
            if isinstance(raw, str):
                msg = json.loads(raw)
                ops[msg.get("op")] = ops.get(msg.get("op"), 0) + 1
                if msg.get("op") == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                        subs[next_sub] = ch["id"]
                        new.append({"id": next_sub, "channelId": ch["id"]})
                        next_sub += 1
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    if stall:
                        # A stalled client: subscribed, never reads again; the server must
                        # not wait for it. Hold the connection until the server goes.
                        await ws.wait_closed()
                        break
                continue
            if raw[0] != 0x01:  # only MessageData
                continue
            sub, _log_time = struct.unpack_from("<IQ", raw, 1)
            payload = raw[13:]
            ch = channels[subs[sub]]
            topic = ch["topic"]
            counts[topic] = counts.get(topic, 0) + 1
            try:
                if ch["encoding"] == "json":
                    doc = json.loads(payload)
                    if topic.startswith("/uav/") and topic.endswith("/state"):
                        states.setdefault(str(doc["uav"]), []).append([doc["episode"], doc["step"]])
                elif ch["encoding"] == "protobuf":
                    if ch["id"] not in decoders:
                        data = base64.b64decode(ch["schema"])
                        schema = Schema(id=ch["id"], name=ch["schemaName"], encoding="protobuf", data=data)
                        decoders[ch["id"]] = factory.decoder_for("protobuf", schema)
                    decoders[ch["id"]](payload)
                else:
                    bad.append({"topic": topic, "encoding": ch["encoding"]})
            except Exception as e:  # noqa: BLE001 - every failure to decode is reported
                bad.append({"topic": topic, "error": str(e)})
    except websockets.exceptions.ConnectionClosed:
        pass
    print(
        json.dumps(
            {
                "channels": {
                    c["topic"]: {"encoding": c["encoding"], "schema": c["schemaName"]} for c in channels.values()
                },
                "counts": counts,
                "bad": bad[:5],
                "states": states,
                "ops": ops,
                "garbage_sent": GARBAGE if garbage else {},
            }
        )
    )


def main():
    args = sys.argv[1:]
    url = args[0]
    timeout = 30.0
    if "--connect-timeout" in args:
        timeout = float(args[args.index("--connect-timeout") + 1])
    asyncio.run(watch(url, timeout, "--stall" in args, "--garbage" in args))


if __name__ == "__main__":
    main()
