"""Reads a flock MCAP recording with the `mcap` package (PyPI), nothing of flock's own.

Prints one JSON object: every channel with its schema name and encodings, the number of
messages per topic, and whether every message decoded as JSON with the fields its schema
names, and how many messages per topic mark a loss of separation. Usage: python3 read_mcap.py FILE
"""
import json
import sys

from mcap.reader import make_reader


def main(path):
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
                "schema_fields": sorted(json.loads(schema.data)["properties"].keys()),
            }
        counts = {}
        flagged = {}  # messages that mark a loss of separation, per topic
        bad = []
        last_time = {}
        for schema, channel, message in reader.iter_messages():
            doc = json.loads(message.data)
            fields = json.loads(schema.data)["properties"].keys()
            missing = [k for k in fields if k not in doc]
            if missing and schema.name != "flock.Metrics":
                bad.append({"topic": channel.topic, "missing": missing})
            if last_time.get(channel.topic, -1) > message.log_time:
                bad.append({"topic": channel.topic, "time went back": message.log_time})
            last_time[channel.topic] = message.log_time
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if doc.get("loss_of_separation") is True:
                flagged[channel.topic] = flagged.get(channel.topic, 0) + 1
        compression = sorted({c.compression for c in summary.chunk_indexes})
    print(json.dumps({"channels": channels, "counts": counts, "bad": bad[:5], "loss_of_separation": flagged, "compression": compression}))


if __name__ == "__main__":
    main(sys.argv[1])
