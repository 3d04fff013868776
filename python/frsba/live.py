"""Live samples of a running frsba run as numpy arrays.

:class:`LiveReader` subscribes to topics of a run's domain (by default the measurement and
command streams) and hands out what arrived as numpy structured arrays, one per topic, whose
dtype is the ctypes mirror's (``frsba.wire``): the same field names, offsets and padding as the
Rust type. :func:`columns` and :func:`frame` flatten one into named columns (``header.seq``,
``duty.0``, as ``frsba export`` names its CSV columns).

Delivery. The services create their topics without iceoryx2's safe overflow: in lockstep a
publisher *waits* at a full subscriber queue (``SUBSCRIBER_BUFFER`` samples), so a Python reader
is a lossless participant like the recorder — it gets every sample, and the chain runs at the
pace of its slowest reader. Keep draining (``poll``/``batches``) or ``close()`` it: a reader
that stops draining holds a lockstep run until the publishers' patience
(``LOSSLESS_PATIENCE_S``) runs out. In real time the publishers never wait; a full queue
loses samples, which the jump in ``header.pub_seq`` shows (:func:`lost`).

:func:`open_pubsub` and :func:`open_event` open a topic or an event service with exactly the
settings the Rust services use (``shared/wire/src/bus.rs``); iceoryx2 refuses a port whose
settings or payload type differ from the service's.
"""

from __future__ import annotations

import ctypes
import os
import time
from collections.abc import Iterable, Iterator

import numpy as np

from . import run, wire


def open_pubsub(node, topic: str, payload=None):
    """The publish-subscribe service of ``topic`` with the Rust services' settings.

    ``payload`` is the ctypes class of the topic (default: ``wire.TOPIC_TYPES[topic]``); its
    ``type_name()``, size and alignment are what iceoryx2 compares with the Rust type's.
    Opened or created: a Python port may be the first of its topic.
    """
    import iceoryx2 as iox2

    payload = payload or wire.TOPIC_TYPES[topic]
    publishers = wire.LOG_PUBLISHERS if topic == wire.topic.LOG else wire.MAX_PUBLISHERS
    return (
        node.service_builder(iox2.ServiceName.new(topic))
        .publish_subscribe(payload)
        .subscriber_max_buffer_size(wire.SUBSCRIBER_BUFFER)
        .enable_safe_overflow(False)
        .history_size(wire.HISTORY)
        .max_publishers(publishers)
        .max_subscribers(wire.MAX_SUBSCRIBERS)
        .max_nodes(wire.MAX_NODES)
        .open_or_create()
    )


def open_event(node, name: str):
    """The event service ``name`` (a doorbell: ``wire.doorbell_name(process)``) with the Rust
    services' settings."""
    import iceoryx2 as iox2

    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_nodes(wire.MAX_NODES)
        .max_notifiers(wire.EVENT_MAX_NOTIFIERS)
        .max_listeners(wire.EVENT_MAX_LISTENERS)
        .open_or_create()
    )


def dtype(cls) -> np.dtype:
    """The numpy dtype of a ctypes mirror (same size, offsets and padding)."""
    dt = np.dtype(cls)
    assert dt.itemsize == ctypes.sizeof(cls)
    return dt


def columns(samples: np.ndarray, prefix: str = "") -> dict[str, np.ndarray]:
    """The scalar columns of a structured array of samples, padding left out.

    Nested fields are joined with ``.`` and array elements numbered, as ``frsba export``
    names its CSV columns: ``header.seq``, ``duty.0``, ``edge_time_s.1.7``.
    """
    out: dict[str, np.ndarray] = {}
    dt = samples.dtype
    for name in dt.names or ():
        if name.startswith("_"):
            continue
        col = samples[name]
        full = f"{prefix}{name}"
        if col.dtype.names:
            out.update(columns(col, full + "."))
        elif col.ndim == 1:
            out[full] = col
        else:
            for idx in np.ndindex(*col.shape[1:]):
                out[full + "." + ".".join(str(i) for i in idx)] = col[(slice(None),) + idx]
    return out


def frame(samples: np.ndarray):
    """A pandas DataFrame of :func:`columns`."""
    import pandas as pd

    return pd.DataFrame(columns(samples))


def lost(samples: np.ndarray) -> int:
    """Samples lost between consecutive received ones of one publisher (``pub_seq`` jumps).

    Counts per ``header.source_pid``: a restarted publisher starts again at 0.
    """
    if len(samples) == 0:
        return 0
    total = 0
    h = samples["header"]
    for pid in np.unique(h["source_pid"]):
        seqs = h["pub_seq"][h["source_pid"] == pid].astype(np.int64)
        gaps = np.diff(seqs) - 1
        total += int(gaps[gaps > 0].sum())
    return total


DEFAULT_TOPICS = (wire.topic.MEASUREMENT, wire.topic.COMMAND)


class LiveReader:
    """Subscribers of ``topics`` in ``domain``, drained into numpy arrays.

    ``history`` samples published before the reader connected come first (default
    ``wire.HISTORY``, what the recorder asks for: a reader that joins a running run gets the
    last ~20 s; ``0`` for none). Use as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        domain: str,
        topics: Iterable[str] = DEFAULT_TOPICS,
        name: str | None = None,
        history: int = wire.HISTORY,
    ):
        self.domain = domain
        self.topics = tuple(topics)
        for t in self.topics:
            if t not in wire.TOPIC_TYPES:
                known = ", ".join(wire.TOPIC_TYPES)
                raise ValueError(f"topic `{t}`: not a frsba topic (known: {known})")
        if not 0 <= history <= wire.HISTORY:
            raise ValueError(f"history {history}: must be in 0..={wire.HISTORY}")
        # A reader is a helper: it must not remove dead nodes (run.config).
        self.node = run.join(domain, name or f"py-reader-{os.getpid()}")
        self._subscribers = {}
        self._sizes = {}
        self.dtypes = {}
        for t in self.topics:
            cls = wire.TOPIC_TYPES[t]
            service = open_pubsub(self.node, t)
            self._subscribers[t] = service.subscriber_builder().history_request(history).create()
            self._sizes[t] = ctypes.sizeof(cls)
            self.dtypes[t] = dtype(cls)
        #: Samples received so far, per topic.
        self.received = {t: 0 for t in self.topics}

    def poll(self, max_per_topic: int | None = None) -> dict[str, np.ndarray]:
        """Everything that has arrived (at most ``max_per_topic`` per topic), per topic.

        A topic with nothing new gets an empty array. Connecting to a publisher that started
        after the reader happens here too (iceoryx2 connects at a receive).
        """
        out = {}
        for t, sub in self._subscribers.items():
            size = self._sizes[t]
            chunks = []
            while max_per_topic is None or len(chunks) < max_per_topic:
                sample = sub.receive()
                if sample is None:
                    break
                chunks.append(ctypes.string_at(sample.payload_ptr, size))
                # Back to the publisher at once: a subscriber may borrow only a few.
                sample.delete()
            self.received[t] += len(chunks)
            out[t] = np.frombuffer(b"".join(chunks), dtype=self.dtypes[t])
        return out

    def batches(
        self,
        duration_s: float | None = None,
        idle_timeout_s: float | None = None,
        poll_interval_s: float = 0.002,
        max_per_topic: int | None = wire.SUBSCRIBER_BUFFER,
    ) -> Iterator[dict[str, np.ndarray]]:
        """Yield :meth:`poll`'s batches as they come (empty ones are not yielded).

        Ends after ``duration_s``, or once nothing arrived for ``idle_timeout_s``; with
        neither, runs until the caller stops iterating.
        """
        start = last = time.monotonic()
        while True:
            batch = self.poll(max_per_topic)
            now = time.monotonic()
            if any(len(a) for a in batch.values()):
                last = now
                yield batch
                continue
            if duration_s is not None and now - start >= duration_s:
                return
            if idle_timeout_s is not None and now - last >= idle_timeout_s:
                return
            time.sleep(poll_interval_s)

    def close(self) -> None:
        """Release the subscribers and the node (publishers stop waiting for this reader)."""
        for sub in self._subscribers.values():
            sub.delete()
        self._subscribers.clear()
        # The node goes with its last reference (the bindings have no explicit delete).
        self.node = None

    def __enter__(self) -> LiveReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def collect(batches: Iterable[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate batches per topic."""
    parts: dict[str, list[np.ndarray]] = {}
    for b in batches:
        for t, a in b.items():
            parts.setdefault(t, []).append(a)
    return {t: np.concatenate(p) for t, p in parts.items()}


def main(argv=None) -> int:
    """``python -m frsba.live RUN_DIR|--domain D``: join a run, drain its measurement and
    command streams until they fall silent, and print what arrived."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m frsba.live", description=main.__doc__)
    p.add_argument("run_dir", nargs="?", help="the run directory (waits for its domain file)")
    p.add_argument("--domain", help="the run's iceoryx2 domain instead of its directory")
    p.add_argument("--idle-s", type=float, default=5.0, help="stop after this long without data")
    p.add_argument("--wait-s", type=float, default=60.0, help="wait this long for the domain")
    args = p.parse_args(argv)
    if bool(args.run_dir) == bool(args.domain):
        p.error("give the run directory or --domain")
    domain = args.domain or run.wait_for_domain(args.run_dir, args.wait_s)
    t0 = time.monotonic()
    counts = {t: 0 for t in DEFAULT_TOPICS}
    gaps = {t: 0 for t in DEFAULT_TOPICS}
    last = {}
    with LiveReader(domain) as reader:
        for batch in reader.batches(idle_timeout_s=args.idle_s):
            for t, a in batch.items():
                if len(a) == 0:
                    continue
                counts[t] += len(a)
                joined = a if t not in last else np.concatenate([last[t], a])
                gaps[t] += lost(joined)
                last[t] = a[-1:]
    elapsed = time.monotonic() - t0 - args.idle_s
    for t in DEFAULT_TOPICS:
        rate = counts[t] / elapsed if elapsed > 0 else 0.0
        print(f"{t}: {counts[t]} samples, {gaps[t]} lost, {rate:.0f} samples/s")
    print(f"domain {domain}: {elapsed:.1f} s from joining to the last sample")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
