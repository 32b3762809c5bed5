"""Read a laneplay log with the official Python MCAP readers and decode every message from the
schemas stored in the file (no laneplay code involved). Exits non-zero on any problem."""
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(path: str) -> int:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            print("no summary/statistics", file=sys.stderr)
            return 1
        counts = Counter()
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            if schema is None or schema.encoding != "protobuf":
                print(f"{channel.topic}: no protobuf schema", file=sys.stderr)
                return 1
            counts[channel.topic] += 1
            if channel.topic == "/laneplay/vehicles" and not decoded.vehicles:
                print("empty VehicleStates", file=sys.stderr)
                return 1
        expected = {
            summary.channels[cid].topic: n
            for cid, n in summary.statistics.channel_message_counts.items()
        }
        if dict(counts) != expected:
            print(f"counts {dict(counts)} != statistics {expected}", file=sys.stderr)
            return 1
        print(f"decoded {sum(counts.values())} messages on {len(counts)} topics")
        for topic, n in sorted(counts.items()):
            print(f"  {topic}: {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
