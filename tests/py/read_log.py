"""The log channel of a frsba recording, read by Foxglove's `mcap` package with its ROS 2
decoder (`mcap-ros2-support`), which knows the message only from the schema in the file
(`rcl_interfaces/msg/Log`).

Prints JSON: the channel's schema name and encodings, and every line decoded, with the MCAP
message's publish time and sequence.
"""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

TOPIC = "frsba/log"


def main(path):
    out = {"channel": None, "lines": []}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for ch in summary.channels.values():
            if ch.topic == TOPIC:
                schema = summary.schemas[ch.schema_id]
                out["channel"] = {
                    "schema": schema.name,
                    "schema_encoding": schema.encoding,
                    "message_encoding": ch.message_encoding,
                }
        for _schema, _channel, message, log in reader.iter_decoded_messages(topics=[TOPIC]):
            out["lines"].append(
                {
                    "stamp_ns": log.stamp.sec * 1_000_000_000 + log.stamp.nanosec,
                    "level": log.level,
                    "name": log.name,
                    "msg": log.msg,
                    "file": log.file,
                    "function": log.function,
                    "line": log.line,
                    "publish_time": message.publish_time,
                    "sequence": message.sequence,
                }
            )
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
