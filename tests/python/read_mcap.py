"""Reads a flock MCAP recording with the `mcap` and `mcap-protobuf-support` packages (PyPI),
nothing of flock's own.

Prints one JSON object: every channel with its schema name and encodings, the number of
messages per topic, whether every message decoded (JSON against the fields its JSON schema
requires, or all of them where it says none are required, as recordings before flock
wrote through Foxglove's SDK did; protobuf through the descriptor set its schema carries),
how many messages per topic mark a loss of separation, and what the 3D panel's channels
hold (entities per scene update, lines on the leader's entity, the frames of /tf). With
--layout LAYOUT (a Foxglove layout JSON), also which of its plot series (`/topic.field`) the
recording has, which name a field their topic lacks, and which name a topic it lacks.
Usage: python3 read_mcap.py FILE [--layout LAYOUT]
"""
import json
import sys

from mcap.reader import make_reader

try:
    from mcap_protobuf.decoder import DecoderFactory
except ImportError:  # a recording of JSON channels only needs no protobuf
    DecoderFactory = None


def json_fields(schema):
    s = json.loads(schema.data)
    if "required" in s:
        return s["required"]
    return list(s.get("properties", {}).keys())


def layout_series(path):
    """The message paths of every Plot panel of a Foxglove layout."""
    with open(path) as f:
        layout = json.load(f)
    return [
        s["value"]
        for panel, config in layout["configById"].items()
        if panel.startswith("Plot!")
        for s in config.get("paths", [])
    ]


def resolve(paths, fields, declared):
    """Sorts a layout's series: found in the messages, declared by the topic's schema but in
    no message (the one-plane fields off the plane), neither, or on a topic not recorded."""
    out = {"resolved": [], "declared_only": [], "missing_field": [], "absent_topic": []}
    for p in paths:
        topic, _, field = p.partition(".")
        field = field.split(".")[0].split("[")[0]
        if topic not in fields:
            out["absent_topic"].append(p)
        elif field in fields[topic]:
            out["resolved"].append(p)
        elif field in declared.get(topic, ()):
            out["declared_only"].append(p)
        else:
            out["missing_field"].append(p)
    return out


def main(path, layout=None):
    factory = DecoderFactory() if DecoderFactory else None
    decoders = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas[ch.schema_id]
            channels[ch.topic] = {
                "schema": schema.name,
                "schema_encoding": schema.encoding,
                "message_encoding": ch.message_encoding,
            }
            if schema.encoding == "jsonschema":
                channels[ch.topic]["schema_fields"] = sorted(json.loads(schema.data).get("properties", {}).keys())
        counts = {}
        flagged = {}  # messages that mark a loss of separation, per topic
        bad = []
        last_time = {}
        scene = {"entities": set(), "leader_lines": set(), "texts": set()}
        tf_frames = set()
        fields = {}  # top-level fields seen per topic
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if last_time.get(topic, -1) > message.log_time:
                bad.append({"topic": topic, "time went back": message.log_time})
            last_time[topic] = message.log_time
            if channel.message_encoding == "json":
                doc = json.loads(message.data)
                fields.setdefault(topic, set()).update(doc.keys())
                missing = [k for k in json_fields(schema) if k not in doc]
                if missing and schema.name != "flock.Metrics":
                    bad.append({"topic": topic, "missing": missing})
                if doc.get("loss_of_separation") is True:
                    flagged[topic] = flagged.get(topic, 0) + 1
                if schema.name == "foxglove.SceneUpdate":
                    entities = doc["entities"]
                    lines = [len(e["lines"]) for e in entities if e["id"] == "uav0"]
                    texts = [t["text"] for e in entities for t in e["texts"]]
                    scene["entities"].add(len(entities))
                    scene["leader_lines"].update(lines)
                    scene["texts"].update(texts)
                elif schema.name == "foxglove.FrameTransform":
                    tf_frames.add((doc["parent_frame_id"], doc["child_frame_id"]))
            elif channel.message_encoding == "protobuf":
                if factory is None:
                    bad.append({"topic": topic, "protobuf": "mcap-protobuf-support is not installed"})
                    continue
                if schema.id not in decoders:
                    decoders[schema.id] = factory.decoder_for("protobuf", schema)
                try:
                    msg = decoders[schema.id](message.data)
                except Exception as e:  # noqa: BLE001 - any failure to decode is reported
                    bad.append({"topic": topic, "protobuf": str(e)})
                    continue
                channels[topic].setdefault("schema_fields", sorted(f.name for f in msg.DESCRIPTOR.fields))
                fields.setdefault(topic, set()).update(f.name for f in msg.DESCRIPTOR.fields)
                if schema.name == "foxglove.SceneUpdate":
                    scene["entities"].add(len(msg.entities))
                    scene["leader_lines"].update(len(e.lines) for e in msg.entities if e.id == "uav0")
                    scene["texts"].update(t.text for e in msg.entities for t in e.texts)
                elif schema.name == "foxglove.FrameTransform":
                    tf_frames.add((msg.parent_frame_id, msg.child_frame_id))
            else:
                bad.append({"topic": topic, "encoding": channel.message_encoding})
        compression = sorted({c.compression for c in summary.chunk_indexes})
    declared = {t: c.get("schema_fields", []) for t, c in channels.items()}
    extra = {"layout": resolve(layout_series(layout), fields, declared)} if layout else {}
    print(
        json.dumps(
            {
                **extra,
                "channels": channels,
                "counts": counts,
                "bad": bad[:5],
                "loss_of_separation": flagged,
                "compression": compression,
                "scene": {k: sorted(v) for k, v in scene.items()},
                "tf": sorted("->".join(p) for p in tf_frames),
            }
        )
    )


if __name__ == "__main__":
    args = sys.argv[1:]
    layout = None
    if "--layout" in args:
        i = args.index("--layout")
        layout = args[i + 1]
        del args[i : i + 2]
    main(args[0], layout)
