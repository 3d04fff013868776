"""The Python controller in the controller's slot of a lockstep pipeline
(``frsba up --controller python:MODULE``): it tracks T3 as the Rust PID does, two runs give the
same indexes, and the valve driver refuses and counts its malformed commands.

Every run controls with one model file identified once (``--model``), so none identifies.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

from frsba import recording, wire

import misbehaving_pid
import pipeline_support as ps

DURATION_S = "6"


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("controller")


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    return ps.session_model(tmp_path_factory)


def tracking(out: Path, model: Path, controller: str, extra_env=None) -> str:
    """A lockstep T3 run of ``controller`` with ``model``; its output (it must succeed)."""
    rc, text = ps.up(
        out,
        "--model",
        str(model),
        "--controller",
        controller,
        "--trajectory",
        "T3",
        "--duration-s",
        DURATION_S,
        extra_env=extra_env,
    )
    assert rc == 0, f"{out.name}: frsba up exited {rc}\n{text}"
    return text


@pytest.fixture(scope="module")
def runs(scratch, model) -> dict[str, Path]:
    """Two lockstep runs of the Python PID and one of the Rust PID, same seed and model."""
    out = {}
    for tag, controller in (
        ("python-1", "python:frsba.examples.pid"),
        ("python-2", "python:frsba.examples.pid"),
        ("rust", "pid"),
    ):
        out[tag] = scratch / tag
        tracking(out[tag], model, controller)
    return out


def test_the_python_pid_tracks_t3_within_1_5_times_the_rust_pids_l2e(runs):
    py, rust = ps.l2_e(runs["python-1"]), ps.l2_e(runs["rust"])
    print(f"L2[e] T3 lockstep: Python PID {py!r} deg, Rust PID {rust!r} deg, ratio {py / rust!r}")
    assert math.isfinite(py) and math.isfinite(rust) and rust > 0
    assert py <= 1.5 * rust, f"Python PID L2[e] {py} > 1.5 x the Rust PID's {rust}"
    # Stronger, on the simulated rig: the same law in the same order of operations, on the
    # same measurements and reference, gives the Rust PID's run bit for bit.
    py_idx = ps.run_json(runs["python-1"])["indexes"]
    rust_idx = ps.run_json(runs["rust"])["indexes"]
    assert py_idx == rust_idx, f"Python {py_idx}\nRust   {rust_idx}"
    # The run was the Python controller's: every tracking command came from a process other
    # than the identification controller, and the episodes named PID.
    j = ps.run_json(runs["python-1"])
    assert j["controller"] == "pid"
    cmds = recording.read(runs["python-1"], topics=[wire.topic.COMMAND])[wire.topic.COMMAND]
    episodes = recording.read(runs["python-1"], topics=[wire.topic.EPISODE])[wire.topic.EPISODE]
    tracking = episodes[episodes["kind"] == int(wire.EpisodeKind.TRACKING)]
    assert len(tracking) >= 1
    ep = int(tracking["header.episode"].iloc[-1])
    relay = episodes[episodes["kind"] == int(wire.EpisodeKind.RELAY)]
    mine = cmds[cmds["header.episode"] == ep]
    theirs = cmds[cmds["header.episode"].isin(relay["header.episode"])]
    assert len(mine) == int(tracking["n_samples"].iloc[-1])
    assert len(theirs) > 0
    assert set(mine["header.source_pid"]).isdisjoint(set(theirs["header.source_pid"]))


def test_two_lockstep_runs_of_the_python_controller_give_the_same_indexes(runs):
    a = ps.run_json(runs["python-1"])["indexes"]
    b = ps.run_json(runs["python-2"])["indexes"]
    print(f"indexes of both runs: {a}")
    assert a == b


def test_malformed_commands_are_refused_counted_and_close_the_valves(scratch, model):
    out = scratch / "misbehaving"
    here = str(Path(__file__).parent)
    path = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH")) if p)
    tracking(out, model, "python:misbehaving_pid", {"PYTHONPATH": path})
    log = (out / "launcher.log").read_text()
    counters = ps.refusals(log)
    assert counters, f"no refusal counters in the valve driver's log:\n{log[-4000:]}"
    # The tracking episode's line (the last): every rule counted its block.
    c = counters[-1]
    print(f"valve driver's refusals: {c}")
    n_nan, n_over, n_stale = (
        len(misbehaving_pid.NAN_AT),
        len(misbehaving_pid.OVER_AT),
        len(misbehaving_pid.STALE_AT),
    )
    assert c["non_finite"] == n_nan, c
    assert c["duty_out_of_range"] == n_over, c
    assert c["rejected"] == n_nan + n_over, c
    assert c["stale_dropped"] >= n_stale, c
    assert c["received"] == c["accepted"] + c["rejected"], c
    # The coils: a refused window holds the last accepted command one period (the driver's
    # rule), then both valves are closed by the watchdog until a valid command comes.
    rec = recording.read(out, topics=[wire.topic.COILS, wire.topic.COMMAND, wire.topic.EPISODE])
    episodes = rec[wire.topic.EPISODE]
    ep = ps.last_tracking_episode(episodes)
    coils = ps.by_seq(rec[wire.topic.COILS], ep)
    for block in (misbehaving_pid.NAN_AT, misbehaving_pid.OVER_AT):
        first, last = block.start, block.stop - 1
        held = coils.loc[first]
        before = coils.loc[first - 1]
        assert held["safety_state"] == int(wire.SafetyState.NORMAL), held
        assert (held["applied_duty.0"], held["applied_duty.1"]) == (
            before["applied_duty.0"],
            before["applied_duty.1"],
        )
        closed = coils.loc[first + 1 : last]
        assert len(closed) == last - first
        assert (closed["safety_state"] == int(wire.SafetyState.WATCHDOG)).all(), closed
        assert (closed["applied_duty.0"] == 0).all() and (closed["applied_duty.1"] == 0).all()
        assert (closed["n_edges.0"] == 0).all() and (closed["initial_on.0"] == 0).all()
        # The next valid command is applied again.
        assert coils.loc[block.stop]["safety_state"] == int(wire.SafetyState.NORMAL)
    # The stale commands changed nothing: those windows applied the proper commands.
    cmds = rec[wire.topic.COMMAND]
    cmds = cmds[(cmds["header.episode"] == ep)]
    for k in misbehaving_pid.STALE_AT:
        # The first published with that sequence (a stale copy of k, sent 3 samples later,
        # carries the same one).
        proper = cmds[cmds["header.seq"] == k].sort_values("header.pub_seq").iloc[0]
        assert coils.loc[k]["safety_state"] == int(wire.SafetyState.NORMAL)
        assert coils.loc[k]["applied_duty.0"] == pytest.approx(proper["duty.0"], abs=1e-9)
        assert coils.loc[k]["applied_duty.1"] == pytest.approx(proper["duty.1"], abs=1e-9)
