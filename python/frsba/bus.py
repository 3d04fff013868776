"""Ports on frsba's iceoryx2 bus with the Rust services' settings.

A Python process that publishes or subscribes beside the Rust services must open every
service exactly as they do (``shared/wire/src/bus.rs``): the same payload type (name, size,
alignment: the ctypes mirrors of :mod:`frsba.wire`), subscriber queues of
``SUBSCRIBER_BUFFER`` samples without safe overflow, ``HISTORY`` samples of history, the same
publisher, subscriber and node limits. iceoryx2 refuses to open a service whose settings
differ from the ones it was created with, so a mismatch is an error at start, never a silent
second service.

Wake-ups are doorbells, as in the Rust services: every consuming process owns one event
service, ``frsba/wake/<process>`` (:func:`frsba.wire.doorbell_name`); an :class:`Outbox` rings
its consumers' doorbells after each sample, and a process blocks on its own
:class:`Doorbell` and then drains its inboxes.

Delivery (what a publisher does at a full subscriber queue) follows the episode's clock, as
``frsba_wire::Delivery``: in lockstep it waits until the subscriber has made room (every
subscriber, the recorder included, gets every sample); in real time it never waits and the
subscriber counts the loss from the jump in ``pub_seq``. iceoryx2's Python publishers fix their
strategy when they are created, so an :class:`Outbox` holds one publisher of each and sends
through the one of the current delivery (:meth:`Outbox.set_lossless`). One difference from the
Rust side: a lossless Python publisher waits for a full queue as long as it takes
(``RetryUntilDelivered``), not ``LOSSLESS_PATIENCE_S``; a dead subscriber's ports are removed
by the next process that joins the domain (as :class:`Bus` does when it joins), or by the
orchestrator's dead-node check after a stall.
"""

from __future__ import annotations

import ctypes
import os
import time
from typing import Generic, Iterable, Optional, Type, TypeVar

import iceoryx2 as iox

from . import live, run, wire

T = TypeVar("T", bound=ctypes.Structure)

#: How long a service sleeps on its doorbell before it looks for a stop request, s (as
#: ``frsba_pipeline::chain::IDLE_WAIT``).
IDLE_WAIT_S = 0.1


class BusError(RuntimeError):
    """A port could not be opened or used; the message names the topic and the action."""


def _port_error(topic: str, action: str, e: BaseException) -> BusError:
    return BusError(f"topic `{topic}`: cannot {action}: {type(e).__name__}: {e}")


def monotonic_ns() -> int:
    """CLOCK_MONOTONIC now, ns: the clock of every header's ``stamp_ns`` and of ``start_ns``."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def stage_history_request(topic: str) -> int:
    """What a chain stage's subscriber asks of the history: the last episode sample (a process
    that joins mid-run learns the episode in progress), nothing elsewhere."""
    return 1 if topic == wire.topic.EPISODE else 0


class Bus:
    """One process's connection to a run's domain, as node ``name``.

    ``clean_dead_nodes`` (default true, as ``Bus::new``): remove what killed processes of the
    domain left, so their ports stop counting as subscribers a lossless publisher waits for.
    A sink passes false (see ``Bus::for_sink``).

    iceoryx2's own signal handling is off: the process keeps Python's (see
    :mod:`frsba.controller`, which stops on SIGINT/SIGTERM).
    """

    def __init__(self, domain: str, name: str, *, clean_dead_nodes: bool = True):
        self.domain = domain
        self.name = name
        #: Every port made here, deleted by :meth:`close` before the node.
        self._ports: list = []
        try:
            self.node = run.join(domain, name, clean_dead_nodes=clean_dead_nodes)
        except run.RunError as e:
            raise BusError(str(e)) from e
        except Exception as e:  # iceoryx2 raises its own exception types
            raise BusError(
                f"iceoryx2 domain `{domain}`: cannot create node `{name}`: "
                f"{type(e).__name__}: {e}"
            ) from e

    def close(self) -> None:
        """Delete every port, then the node: its files in /dev/shm go with them (Python's
        exit alone does not drop them in order). The ports of this bus are unusable after."""
        for p in reversed(self._ports):
            try:
                p.delete()
            except Exception:
                pass  # already deleted
        self._ports.clear()
        self.node = None

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.close()

    # -- services (live.py opens them with the Rust services' settings) ---------------------

    def _pubsub(self, topic: str, t: Type[T]):
        try:
            return live.open_pubsub(self.node, topic, t)
        except Exception as e:
            raise _port_error(topic, f"open the service (payload {t.type_name()})", e) from e

    def _event(self, name: str):
        try:
            return live.open_event(self.node, name)
        except Exception as e:
            raise _port_error(name, "open the event service", e) from e

    # -- ports -----------------------------------------------------------------------------

    def outbox(self, topic: str, t: Type[T], consumers: Iterable[str] = ()) -> "Outbox[T]":
        """A publisher of ``t`` on ``topic`` that rings the doorbells of ``consumers`` (process
        names, :class:`frsba.wire.names`) after each sample; lossless until told otherwise."""
        service = self._pubsub(topic, t)
        try:
            lossless = (
                service.publisher_builder()
                .backpressure_strategy(iox.BackpressureStrategy.RetryUntilDelivered)
                .create()
            )
            lossy = (
                service.publisher_builder()
                .backpressure_strategy(iox.BackpressureStrategy.DiscardData)
                .create()
            )
        except Exception as e:
            raise _port_error(topic, "create the publisher", e) from e
        self._ports += [lossless, lossy]
        doorbells = []
        for c in consumers:
            bell = wire.doorbell_name(c)
            try:
                doorbells.append(self._event(bell).notifier_builder().create())
                self._ports.append(doorbells[-1])
            except BusError:
                raise
            except Exception as e:
                raise _port_error(bell, "create the notifier", e) from e
        return Outbox(topic, t, lossless, lossy, doorbells)

    def inbox(self, topic: str, t: Type[T], history: Optional[int] = None) -> "Inbox[T]":
        """A subscriber of ``t`` on ``topic``: by default a chain stage's (of the history only
        the episode in progress); ``history=wire.HISTORY`` for a sink's."""
        service = self._pubsub(topic, t)
        want = stage_history_request(topic) if history is None else history
        try:
            sub = service.subscriber_builder().history_request(want).create()
        except Exception as e:
            raise _port_error(topic, "create the subscriber", e) from e
        self._ports.append(sub)
        return Inbox(topic, t, sub)

    def doorbell(self, process: str) -> "Doorbell":
        """``process``'s doorbell, to block on."""
        name = wire.doorbell_name(process)
        try:
            listener = self._event(name).listener_builder().create()
        except BusError:
            raise
        except Exception as e:
            raise _port_error(name, "create the listener", e) from e
        self._ports.append(listener)
        return Doorbell(name, listener)

    def ringer(self, process: str) -> "Ringer":
        """Rings ``process``'s doorbell."""
        name = wire.doorbell_name(process)
        try:
            notifier = self._event(name).notifier_builder().create()
        except BusError:
            raise
        except Exception as e:
            raise _port_error(name, "create the notifier", e) from e
        self._ports.append(notifier)
        return Ringer(name, notifier)


class Outbox(Generic[T]):
    """A publisher and the doorbells of its consumers (``Outbox`` of ``bus.rs``)."""

    def __init__(self, topic, t, lossless, lossy, doorbells):
        self.topic = topic
        self.type = t
        self._publishers = (lossless, lossy)
        self._lossless = True
        self._doorbells = doorbells
        #: Samples sent so far: the next ``pub_seq`` of each publisher.
        self._sent = [0, 0]
        self._pid = os.getpid()

    def set_lossless(self, lossless: bool) -> None:
        """Lockstep (wait at a full queue) or real time (never wait): from the episode's clock."""
        self._lossless = lossless

    @property
    def lossless(self) -> bool:
        return self._lossless

    def update_connections(self) -> None:
        """Deliver the history to subscribers that connected since the last send."""
        for p in self._publishers:
            try:
                p.update_connections()
            except Exception as e:
                raise _port_error(self.topic, "update the connections", e) from e

    def send(self, value: T) -> None:
        """Publish a copy of ``value``, numbered with the publisher's ``pub_seq`` and stamped
        with this process's id (``source_pid``), then ring every consumer's doorbell."""
        i = 0 if self._lossless else 1
        value.header.pub_seq = self._sent[i]
        value.header.source_pid = self._pid
        self._sent[i] += 1
        try:
            self._publishers[i].send_copy(value)
        except Exception as e:
            raise _port_error(self.topic, "send", e) from e
        for d in self._doorbells:
            try:
                d.notify()
            except Exception as e:
                raise _port_error(self.topic, "ring the doorbell", e) from e

    def close(self) -> None:
        for p in self._publishers:
            p.delete()
        for d in self._doorbells:
            d.delete()


class Inbox(Generic[T]):
    """A subscriber of one topic; samples come out as copies (ctypes structures)."""

    def __init__(self, topic, t, subscriber):
        self.topic = topic
        self.type = t
        self._sub = subscriber
        self._size = ctypes.sizeof(t)

    def receive_with_origin(self) -> Optional[tuple[int, T]]:
        """The oldest unread sample with the id of the publisher port that sent it, or None."""
        try:
            s = self._sub.receive()
        except Exception as e:
            raise _port_error(self.topic, "receive", e) from e
        if s is None:
            return None
        try:
            value = self.type.from_buffer_copy(ctypes.string_at(s.payload_ptr, self._size))
            origin = s.header.publisher_id.value
        finally:
            s.delete()
        return origin, value

    def receive(self) -> Optional[T]:
        """The oldest unread sample, copied out, or None."""
        got = self.receive_with_origin()
        return None if got is None else got[1]

    def latest(self) -> Optional[T]:
        """The newest unread sample, dropping older ones."""
        last = None
        while (s := self.receive()) is not None:
            last = s
        return last

    def close(self) -> None:
        self._sub.delete()


class Doorbell:
    """The event a process blocks on."""

    def __init__(self, name, listener):
        self.name = name
        self._listener = listener

    def wait(self, timeout_s: float = IDLE_WAIT_S) -> bool:
        """Block until rung or ``timeout_s``; True if rung. Every pending ring is consumed. A
        signal ends the wait early and counts as not rung."""
        try:
            got = self._listener.timed_wait(iox.Duration.from_secs_f64(max(timeout_s, 0.0)))
        except Exception as e:
            if "Interrupt" in f"{type(e).__name__} {e}":
                return False
            raise _port_error(self.name, "wait on the doorbell", e) from e
        return len(got) > 0

    def close(self) -> None:
        self._listener.delete()


class Ringer:
    """Rings one process's doorbell."""

    def __init__(self, name, notifier):
        self.name = name
        self._notifier = notifier

    def ring(self) -> None:
        try:
            self._notifier.notify()
        except Exception as e:
            raise _port_error(self.name, "ring the doorbell", e) from e

    def close(self) -> None:
        self._notifier.delete()
