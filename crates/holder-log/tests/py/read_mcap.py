#!/usr/bin/env python3
"""Independent reader of holder MCAP logs.

Decodes every message on every topic of the given file with the PyPI packages `mcap` and
`mcap-ros2-support` (pip install mcap mcap-ros2-support) and prints, as JSON, the number of
messages per topic, the schema name per topic and a few decoded fields for spot checks.
Exits non-zero if any message fails to decode.
"""

import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def num(x):
    """A float as JSON can carry it: non-finite values become their text."""
    return x if math.isfinite(x) else repr(x)


def main() -> int:
    if len(sys.argv) != 2:
        print("usage: read_mcap.py FILE.mcap", file=sys.stderr)
        return 2
    counts = {}
    schemas = {}
    samples = {}
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            schemas[topic] = schema.name
            if topic not in samples:
                if topic == "/joint_states":
                    samples[topic] = {"name": list(decoded.name),
                                      "position0": num(decoded.position[0]) if decoded.position else None}
                elif topic == "/robot_description":
                    samples[topic] = {"length": len(decoded.data)}
                elif topic == "/controller/state":
                    samples[topic] = {"tick": decoded.tick, "fault_text": decoded.fault_text}
                elif topic == "/wrench/sensor":
                    samples[topic] = {"frame_id": decoded.header.frame_id,
                                      "fx": num(decoded.wrench.force.x)}
            if topic == "/operator/reply":
                # Every reply, field by field, to compare with what was written.
                samples.setdefault(topic, []).append({
                    "sec": decoded.header.stamp.sec,
                    "nanosec": decoded.header.stamp.nanosec,
                    "frame_id": decoded.header.frame_id,
                    "tick": decoded.tick,
                    "request_seq": decoded.request_seq,
                    "client_id": decoded.client_id,
                    "action": decoded.action,
                    "action_name": decoded.action_name,
                    "ok": decoded.ok,
                    "text": decoded.text,
                })
        metadata = {}
        for record in reader.iter_metadata():
            metadata[record.name] = dict(record.metadata)
    print(json.dumps({"counts": counts, "schemas": schemas, "samples": samples,
                      "metadata_names": sorted(metadata)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
