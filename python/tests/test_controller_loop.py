"""The Python controller's loop (``frsba.controller.serve``) against ports a test drives, in a
domain of its own: what ``answer_each`` does — tracking episodes only, every measurement
answered in order with the header the Rust controller writes, a repeated measurement answered
again without stepping the controller, an older one dropped, one of an episode not applied yet
held for it, doorbells rung both ways — and a clean stop. The reference is the Rust core's
(``frsba trajectory``)."""

from __future__ import annotations

import math
import threading
import time

import pytest

from frsba import controller as fc
from frsba import wire
from frsba.bus import Bus

import pipeline_support as ps

HZ = 200.0


class Recording(fc.Controller):
    """Duty k/1000 on the charging valve; remembers what it was asked."""

    def __init__(self):
        self.started: list[int] = []
        self.steps: list[tuple[int, int]] = []
        self.episode = None

    def start(self, episode):
        self.started.append(episode.id)
        self.episode = episode

    def step(self, k, m):
        self.steps.append((self.episode.id, k))
        return (k / 1000.0, 0.0)


def episode(id_: int, kind: wire.EpisodeKind, n: int, trajectory: str = "T3"):
    e = wire.EpisodeSample()
    e.header.episode = id_
    e.kind = int(kind)
    e.controller = int(wire.ControllerCode.PID)
    e.n_samples = n
    e.pid_gains[0], e.pid_gains[1], e.pid_gains[2] = 1.0, 2.0, 0.1
    wire.set_text(e.trajectory, trajectory)
    return e


def measurement(id_: int, k: int) -> wire.MeasurementSample:
    m = wire.MeasurementSample()
    m.header.episode = id_
    m.header.seq = k
    m.header.sample_time_ns = fc.sample_time_ns(k, HZ)
    m.header.source_id = int(wire.SourceId.SENSOR)
    m.time_s = k / HZ
    m.angle_deg = 20.0
    m.rate_dps = 1.0
    return m


def take(inbox, n: int, timeout_s: float = 10.0) -> list:
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        s = inbox.receive()
        if s is None:
            time.sleep(0.001)
        else:
            got.append(s)
    return got


def nothing_for(inbox, s: float) -> None:
    got = take(inbox, 1, timeout_s=s)
    assert not got, f"unexpected {[(c.header.episode, c.header.seq) for c in got]}"


@pytest.fixture
def loop(domain):
    """``serve`` on a thread in ``domain``, and the test's side of the bus."""
    config = ps.CONFIG
    refs = fc.References(fc.find_frsba(), config, HZ)
    ctl = Recording()
    stop = fc._Stop()
    ready = threading.Event()
    result: dict = {}
    with Bus(domain, "test-orchestrator") as test, Bus(domain, "controller") as bus:
        episodes = test.outbox(wire.topic.EPISODE, wire.EpisodeSample, [wire.names.CONTROLLER])
        meas = test.outbox(wire.topic.MEASUREMENT, wire.MeasurementSample, [wire.names.CONTROLLER])
        commands = test.inbox(wire.topic.COMMAND, wire.CommandSample)
        valve_bell = test.doorbell(wire.names.VALVE_DRIVER)
        ringer = test.ringer(wire.names.CONTROLLER)

        def body():
            try:
                result["why"] = fc.serve(bus, ctl, refs, HZ, stop, ready=ready.set)
            except BaseException as e:  # noqa: BLE001 - reported by the test
                result["error"] = e

        t = threading.Thread(target=body, daemon=True)
        t.start()
        assert ready.wait(10), "serve never said ready"
        try:
            yield ctl, episodes, meas, commands, valve_bell, refs
        finally:
            stop.requested, stop.why = True, "test"
            ringer.ring()
            t.join(10)
        assert not t.is_alive(), "serve did not stop"
        assert "error" not in result, result.get("error")
        assert result["why"] == "test: stopped"


def test_the_loop_answers_tracking_measurements_as_answer_each_does(loop):
    ctl, episodes, meas, commands, valve_bell, refs = loop
    # An identification episode is not the Python controller's: no answer.
    episodes.send(episode(1, wire.EpisodeKind.RELAY, 100))
    for k in range(5):
        meas.send(measurement(1, k))
    nothing_for(commands, 0.3)
    assert ctl.started == []

    # Tracking: every measurement answered in order, with the Rust controller's header.
    episodes.send(episode(2, wire.EpisodeKind.TRACKING, 50))
    for k in range(5):
        meas.send(measurement(2, k))
    got = take(commands, 5)
    assert [c.header.seq for c in got] == list(range(5))
    table = refs.get("T3", 50)
    for k, c in enumerate(got):
        assert c.header.episode == 2 and c.measurement_seq == k
        assert c.header.source_id == int(wire.SourceId.CONTROLLER)
        assert c.header.sample_time_ns == k * 5_000_000
        assert c.header.pub_seq == k and c.header.source_pid > 0
        assert (c.duty[0], c.duty[1]) == (k / 1000.0, 0.0)
        assert c.mode == (wire.MODE_HOLD if k == 0 else wire.MODE_CHARGE)
        assert list(c.reference) == list(table.table[k, 2:])
    assert valve_bell.wait(1.0), "the valve driver's doorbell was not rung"
    assert ctl.started == [2]

    # A repeat of the last one: the same answer, the controller not stepped again; an older
    # one: dropped.
    steps = len(ctl.steps)
    meas.send(measurement(2, 4))
    (again,) = take(commands, 1)
    assert (again.header.seq, again.duty[0]) == (4, got[4].duty[0])
    meas.send(measurement(2, 1))
    nothing_for(commands, 0.3)
    assert len(ctl.steps) == steps

    # A measurement of an episode not applied yet is held, and answered first once it is.
    meas.send(measurement(3, 0))
    nothing_for(commands, 0.3)
    episodes.send(episode(3, wire.EpisodeKind.TRACKING, 50, "T4"))
    meas.send(measurement(3, 1))
    got = take(commands, 2)
    assert [(c.header.episode, c.header.seq) for c in got] == [(3, 0), (3, 1)]
    assert ctl.started == [2, 3]
    t4 = refs.get("T4", 50)
    assert list(got[1].reference) == list(t4.table[1, 2:])


def test_the_reference_is_the_cores_and_off_grid_times_interpolate():
    refs = fc.References(fc.find_frsba(), ps.CONFIG, HZ)
    t3 = refs.get("T3", 400)
    assert len(t3) == 400
    # θd = 35 − 20·cos(πt) (trajectories.toml), within the core's rounding.
    for k in (0, 37, 399):
        assert t3.at(k, k / HZ)[0] == pytest.approx(35 - 20 * math.cos(math.pi * k / HZ), abs=1e-9)
    # Half-way between two samples: the mean of the rows.
    mid = t3.at(10, 10.5 / HZ)
    assert mid[0] == pytest.approx((t3.angle_deg[10] + t3.angle_deg[11]) / 2)
    # A shorter table is a slice of the one read; a longer one is read again.
    assert refs.get("T3", 10).table.tolist() == t3.table[:10].tolist()
    assert len(refs.get("T3", 500)) == 500
    with pytest.raises(fc.ControllerError, match="trajectory T9: no such trajectory"):
        refs.get("T9", 10)


def test_an_emergency_stop_on_the_run_ends_the_loop(domain):
    """``frsba stop`` publishes on ``frsba/run/stop``: the controller ends its loop (exit 0)."""
    refs = fc.References(fc.find_frsba(), ps.CONFIG, HZ)
    ready = threading.Event()
    result: dict = {}
    with Bus(domain, "test-stop") as test, Bus(domain, "controller") as bus:
        stops = test.outbox(wire.topic.STOP, wire.StopSample, [wire.names.CONTROLLER])

        def body():
            result["why"] = fc.serve(bus, Recording(), refs, HZ, fc._Stop(), ready=ready.set)

        t = threading.Thread(target=body, daemon=True)
        t.start()
        assert ready.wait(10)
        s = wire.StopSample()
        wire.set_text(s.reason, "test stop")
        stops.send(s)
        t.join(5)
        assert not t.is_alive(), "the loop did not end on the stop request"
    assert result["why"] == "emergency stop (test stop): stopped"
