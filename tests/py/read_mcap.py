"""An independent reader of a frsba recording: Foxglove's `mcap` package with its ROS 2
decoder (`mcap-ros2-support`), which knows nothing of frsba but the schemas in the file.

Prints JSON: every channel with its schema name, schema encoding, message encoding and message
count, and from every topic the first and the last decoded message as nested dicts.
"""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(msg):
    """A decoded ROS 2 message as plain JSON values."""
    if hasattr(msg, "__slots__"):
        return {k: plain(getattr(msg, k)) for k in msg.__slots__}
    if isinstance(msg, (list, tuple)):
        return [plain(v) for v in msg]
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    return msg


def main(path):
    out = {"channels": {}, "first": {}, "last": {}}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for cid, ch in summary.channels.items():
            schema = summary.schemas[ch.schema_id]
            out["channels"][ch.topic] = {
                "schema": schema.name,
                "schema_encoding": schema.encoding,
                "message_encoding": ch.message_encoding,
                "count": summary.statistics.channel_message_counts.get(cid, 0),
            }
        counts = {}
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            t = channel.topic
            counts[t] = counts.get(t, 0) + 1
            if t not in out["first"]:
                out["first"][t] = plain(decoded)
            out["last"][t] = plain(decoded)
        out["decoded"] = counts
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
