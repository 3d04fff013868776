"""Copy a recording without one topic, with Foxglove's `mcap` writer: what a recording of real
hardware looks like when the topic is `frsba/plant/truth` (no simulator, no truth).

Usage: strip_topic.py IN.mcap OUT.mcap TOPIC. Schemas, channels, every other message (log time,
publish time, sequence), the attachments and the metadata are copied as they are; the chunks
are zstd-compressed as frsba writes them. Prints the number of messages dropped.
"""
import sys

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer


def main(src, dst, topic):
    dropped = 0
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        header = reader.get_header()
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile, library=header.library)
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic == topic:
                dropped += 1
                continue
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schemas.get(channel.schema_id, 0),
                    channel.metadata,
                )
            writer.add_message(
                channels[channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        for a in reader.iter_attachments():
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, m.metadata)
        writer.finish()
    print(dropped)


if __name__ == "__main__":
    main(*sys.argv[1:4])
