"""Reads a flinch trajectory.mcap with the PyPI `mcap` reader and prints a JSON summary.

Usage: read_mcap.py FILE

Reads the file twice: with the seeking reader (summary section and chunk indexes, chunk CRCs
checked) and with the non-seeking one (front to back, data-section CRC checked). Prints:

    {"header": {...}, "statistics": {...}, "compression": [...], "metadata": {name: {...}},
     "channels": {topic: {"count", "schema", "schema_encoding", "message_encoding",
                          "schema_title", "first", "last"}},
     "event_types": {type: count}, "linear_count": n, "errors": [...]}

`errors` lists every inconsistency found (sequence gaps, log time not matching `timestamp`,
times going backwards, unequal JSON array lengths); the caller asserts it is empty.
"""

import io
import json
import sys

from mcap.reader import NonSeekingReader, make_reader


def main() -> None:
    path = sys.argv[1]
    errors = []
    channels = {}
    event_types = {}
    sequences = {}
    last_time = -1

    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        stats = summary.statistics
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            data = json.loads(message.data)
            topic = channel.topic
            entry = channels.get(topic)
            if entry is None:
                entry = {
                    "count": 0,
                    "schema": schema.name,
                    "schema_encoding": schema.encoding,
                    "schema_title": json.loads(schema.data).get("title"),
                    "message_encoding": channel.message_encoding,
                    "first": data,
                }
                channels[topic] = entry
            entry["count"] += 1
            entry["last"] = data

            expected = sequences.get(topic, 0)
            if message.sequence != expected:
                errors.append(f"{topic}: sequence {message.sequence}, expected {expected}")
            sequences[topic] = message.sequence + 1
            if message.log_time < last_time:
                errors.append(f"{topic}: log time {message.log_time} after {last_time}")
            last_time = message.log_time
            if message.publish_time != message.log_time:
                errors.append(f"{topic}: publish time differs from log time")
            ts = data.get("timestamp", {})
            if ts.get("sec", -1) * 1_000_000_000 + ts.get("nsec", 0) != message.log_time:
                errors.append(f"{topic}: timestamp {ts} is not log time {message.log_time}")
            if not isinstance(data.get("tick"), int):
                errors.append(f"{topic}: no integer tick in {data}")
            if topic == "/joint_states" and len(data["name"]) != len(data["position"]):
                errors.append(f"{topic}: {len(data['name'])} names, {len(data['position'])} positions")
            if topic == "/servo/goal" and len(data["id"]) != len(data["goal"]):
                errors.append(f"{topic}: ids and goals differ in length")
            if topic == "/servo/present" and len(data["id"]) != len(data["present"]):
                errors.append(f"{topic}: ids and present differ in length")
            if topic == "/events":
                event_types[data["type"]] = event_types.get(data["type"], 0) + 1

        f.seek(0)
        linear = NonSeekingReader(io.BytesIO(f.read()), validate_crcs=True)
        linear_count = sum(1 for _ in linear.iter_messages())

    for channel_id, count in stats.channel_message_counts.items():
        topic = summary.channels[channel_id].topic
        if channels.get(topic, {}).get("count") != count:
            errors.append(f"{topic}: statistics count {count}, read {channels.get(topic)}")

    print(
        json.dumps(
            {
                "header": {"profile": header.profile, "library": header.library},
                "statistics": {
                    "message_count": stats.message_count,
                    "channel_count": stats.channel_count,
                    "schema_count": stats.schema_count,
                    "chunk_count": stats.chunk_count,
                    "metadata_count": stats.metadata_count,
                    "message_start_time": stats.message_start_time,
                    "message_end_time": stats.message_end_time,
                },
                "compression": sorted({c.compression for c in summary.chunk_indexes}),
                "metadata": metadata,
                "channels": channels,
                "event_types": event_types,
                "linear_count": linear_count,
                "errors": errors,
            },
            sort_keys=True,
        )
    )


if __name__ == "__main__":
    main()
