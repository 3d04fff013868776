"""Must show: in real time, the Python controller takes over from ARC mid-run.

``frsba up --clock realtime --controller arc`` tracks T3; two seconds into the tracking run the
Rust controller gets SIGTERM (process-compose.yaml restarts it only on failure, so it stays
down) and ``python -m frsba.examples.pid`` is started on the run's domain. The run completes;
while no controller ran, the valve driver's watchdog kept both valves closed (the coils of the
recording: applied duty 0, safety state watchdog; the plant's valves closed); afterwards the
Python controller's commands are what the valves apply.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from frsba import recording, run as frun, wire
from frsba.bus import Bus, monotonic_ns

import pipeline_support as ps

DURATION_S = 8.0
#: The Rust controller is stopped at this sample of the tracking run (2 s in).
STOP_AT = 400


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    return ps.session_model(tmp_path_factory)


def tracking_episode(domain: str, timeout_s: float) -> wire.EpisodeSample:
    """The real-time tracking episode of the run, once the orchestrator has published it."""
    with Bus(domain, "pytest-watch", clean_dead_nodes=False) as bus:
        inbox = bus.inbox(wire.topic.EPISODE, wire.EpisodeSample, history=8)

        def probe():
            while (e := inbox.receive()) is not None:
                if e.kind == wire.EpisodeKind.TRACKING and e.clock == wire.CLOCK_REALTIME:
                    return e
            return None

        return ps.wait_for("real-time tracking episode", probe, timeout_s)


def test_the_python_controller_takes_over_from_arc_in_real_time(tmp_path, model):
    out = tmp_path / "takeover"
    args = ps.up_args(
        out,
        "--model",
        str(model),
        "--clock",
        "realtime",
        "--controller",
        "arc",
        "--trajectory",
        "T3",
        "--duration-s",
        str(DURATION_S),
    )
    python_pid = None
    with ps.Process(args, tmp_path / "up.log") as up:
        domain = frun.wait_for_domain(out, timeout_s=30)
        episode = tracking_episode(domain, timeout_s=120)
        period_ns = 1e9 / 200.0
        # Two seconds into the tracking run, SIGTERM to the Rust controller.
        ps.wait_for(
            f"sample {STOP_AT}",
            lambda: monotonic_ns() >= episode.start_ns + STOP_AT * period_ns,
            timeout_s=30,
        )
        rust = [pid for pid, exe in ps.children(up.pid) if exe == "frsba-controller"]
        assert len(rust) == 1, ps.children(up.pid)
        os.kill(rust[0], signal.SIGTERM)
        ps.wait_for(
            "the Rust controller's exit", lambda: not os.path.exists(f"/proc/{rust[0]}"), 10
        )
        time.sleep(0.3)
        env = ps.env()
        env["FRSBA_BIN_DIR"] = str(ps.bin_dir())
        py = ps.Process(
            [ps.python(), "-m", "frsba.examples.pid"]
            + ["--domain", domain, "--config", str(ps.CONFIG)],
            tmp_path / "python-controller.log",
            env,
        )
        try:
            ps.wait_for("`ready` of the Python controller", lambda: "ready" in py.text(), 30)
            python_pid = py.pid
            rc = up.wait(timeout_s=120)
            up_text = up.text()
            assert rc == 0, f"frsba up exited {rc}\n{up_text}"
            assert py.popen.poll() is None, f"the Python controller died:\n{py.text()}"
        finally:
            py_rc = py.stop()
            py_text = py.text()
    left = ps.cleanup_domain(out)
    assert py_rc == 0, f"the Python controller exited {py_rc}:\n{py_text}"
    assert "SIGTERM: stopped" in py_text, py_text

    j = ps.run_json(out)
    restarts = [r for r in j["restarts"] if r["process"] == "controller"]
    assert restarts, j["restarts"]
    print(f"run: L2[e] {j['indexes']['L2_e']:.3f} deg, restarts {j['restarts']}, leftovers {left}")

    rec = recording.read(out, topics=[wire.topic.COILS, wire.topic.COMMAND, wire.topic.TRUTH])
    ep = episode.header.episode
    coils = ps.by_seq(rec[wire.topic.COILS], ep)
    cmds = rec[wire.topic.COMMAND]
    cmds = cmds[cmds["header.episode"] == ep]
    by_rust = cmds[cmds["header.source_pid"] == rust[0]]
    by_python = cmds[cmds["header.source_pid"] == python_pid]
    assert len(by_rust) > 0 and len(by_python) > 0
    last_rust = int(by_rust["header.seq"].max())
    first_python = int(by_python["header.seq"].min())
    gap = first_python - last_rust - 1
    print(
        f"last Rust command k={last_rust}, first Python command k={first_python}: "
        f"{gap} windows ({gap * 5} ms) without a controller"
    )
    assert last_rust >= STOP_AT - 5 and gap > 2
    # No controller: the last command is held one period, then the watchdog closes both.
    idle = coils.loc[last_rust + 2 : first_python - 1]
    # (A driver that stalls — a busy machine — goes on from the window the clock is in, so a
    # window may have no schedule at all; the plant's board then holds its coils closed.)
    assert len(idle) >= 0.95 * (gap - 1), (len(idle), gap)
    assert (idle["safety_state"] == int(wire.SafetyState.WATCHDOG)).all()
    assert (idle["applied_duty.0"] == 0).all() and (idle["applied_duty.1"] == 0).all()
    assert (idle["initial_on.0"] == 0).all() and (idle["initial_on.1"] == 0).all()
    assert (idle["n_edges.0"] == 0).all() and (idle["n_edges.1"] == 0).all()
    # The plant's valves closed too, once a pulse of the held window has ended (its close
    # delay is 1.5 ms): truth at the start of each later window.
    truth = ps.by_seq(rec[wire.topic.TRUTH], ep)
    shut = truth.loc[last_rust + 3 : first_python]
    assert len(shut) > 0
    assert (shut["valve_open.0"] == 0).all() and (shut["valve_open.1"] == 0).all()
    # After: the windows apply the Python controller's commands — each window its own command,
    # or (a window whose command came late: a stall of the chain, the controller's first
    # answers to the measurements queued while it started) the one before, held by the driver,
    # or none (the watchdog). Never anyone else's.
    py_cmd = by_python.drop_duplicates("header.seq").set_index("header.seq")
    after = coils.loc[first_python:]
    common = after.index.intersection(py_cmd.index)
    assert len(common) >= 0.9 * len(after), (len(common), len(after))

    def same(k, j):
        return j in py_cmd.index and np.isclose(
            after.loc[k, "applied_duty.0"], py_cmd.loc[j, "duty.0"], atol=1e-9
        ) and np.isclose(after.loc[k, "applied_duty.1"], py_cmd.loc[j, "duty.1"], atol=1e-9)

    normal = after["safety_state"] == int(wire.SafetyState.NORMAL)
    own = [k for k in common if normal[k] and same(k, k)]
    held = [k for k in after.index if normal[k] and not same(k, k) and same(k, k - 1)]
    other = [k for k in after.index if normal[k] and k not in own and k not in held]
    closed = after[~normal]
    print(
        f"{len(after)} windows after the takeover: {len(own)} apply their Python command, "
        f"{len(held)} hold the previous one, {len(closed)} closed (watchdog), {len(other)} other"
    )
    assert other == [], after.loc[other]
    assert (closed["applied_duty.0"] == 0).all() and (closed["applied_duty.1"] == 0).all()
    assert len(own) >= 0.8 * len(after), (len(own), len(after))
