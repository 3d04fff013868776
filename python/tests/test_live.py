"""The live reader against a real lockstep pipeline (``frsba up --duration-s 1``): it joins
as soon as the run's domain exists and must see every measurement and command the run
published — the same samples, in the same order, as the recorder wrote (``frsba export``)."""

from __future__ import annotations

import subprocess

import numpy as np
import pandas as pd
import pytest

from frsba import live, recording, run, wire


@pytest.fixture(scope="module")
def exported(lockstep_run, bin_dir, tmp_path_factory):
    """The run's recording as the Rust side reads it: ``frsba export --csv``."""
    assert lockstep_run.exit_code == 0, lockstep_run.output[-4000:]
    csv = tmp_path_factory.mktemp("export")
    subprocess.run(
        [str(bin_dir / "frsba"), "export", str(lockstep_run.out), "--csv", str(csv)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    return csv


def _csv(dir, topic):
    return pd.read_csv(dir / (topic.replace("/", "_") + ".csv"))


@pytest.mark.parametrize("topic", [wire.topic.MEASUREMENT, wire.topic.COMMAND])
def test_the_python_subscriber_sees_every_sample_in_lockstep(lockstep_run, exported, topic):
    got = lockstep_run.live[topic]
    rust = _csv(exported, topic)
    # Every sample the recorder got, no more, no fewer, in the same order.
    assert len(got) == len(rust), f"{topic}: Python {len(got)}, recording {len(rust)}"
    h = got["header"]
    np.testing.assert_array_equal(h["episode"], rust["header.episode"])
    np.testing.assert_array_equal(h["seq"], rust["header.seq"])
    # One publisher, numbered 0, 1, 2, …: nothing lost on the way.
    assert len(np.unique(h["source_pid"])) == 1
    np.testing.assert_array_equal(h["pub_seq"], np.arange(len(got)))
    assert live.lost(got) == 0
    # And the values are the published ones.
    cols = live.columns(got)
    for name in rust.columns:
        np.testing.assert_array_equal(cols[name], rust[name].to_numpy(), err_msg=name)
    # The whole run: identification's episodes and the tracking run.
    assert len(np.unique(h["episode"])) >= 3


def test_the_run_is_found_from_its_directory_and_its_output(lockstep_run):
    assert run.domain_of(lockstep_run.out) == lockstep_run.domain
    log = (lockstep_run.out / "launcher.log").read_text()
    assert run.domain_from_output(log) == lockstep_run.domain
    # frsba up's own output ends with the run directory, whose file names the domain.
    assert run.domain_from_output(f"frsba up: run directory {lockstep_run.out}\n") == (
        lockstep_run.domain
    )
    # frsba up prints the domain as it starts, so a reader can join the running run.
    line = next(
        line for line in lockstep_run.output.splitlines() if line.startswith("frsba up: domain ")
    )
    assert run.domain_from_output(line) == lockstep_run.domain
    # The run's domain left nothing in /dev/shm.
    assert run.domain_files(lockstep_run.domain) == []


def test_a_missing_run_directory_is_named(tmp_path):
    with pytest.raises(run.RunError, match=str(tmp_path / "domain")):
        run.domain_of(tmp_path)
    (tmp_path / "domain").write_text("not a domain\n")
    with pytest.raises(run.RunError, match="`not a domain` is not a domain name"):
        run.domain_of(tmp_path)
    with pytest.raises(run.RunError, match="no domain in the output"):
        run.domain_from_output("nothing here")


def test_an_unknown_topic_is_refused_by_name(domain):
    with pytest.raises(ValueError, match="topic `frsba/nope`: not a frsba topic"):
        live.LiveReader(domain, ["frsba/nope"])


def test_a_run_that_cannot_start_ends_at_once_naming_the_argument(start_up):
    """conftest's ``start_up`` on a run refused before any process starts: its exit code and
    its output (``Up.output``), and no domain left behind."""
    up = start_up("--trajectory", "T9", timeout_s=60)
    assert up.wait() != 0
    assert "--trajectory T9: no such trajectory" in up.output()
    assert not (up.out / "domain").exists()


def test_in_real_time_a_reader_that_keeps_up_loses_nothing(start_up, identified_model, bin_dir):
    """``frsba up --clock realtime`` with the session's model: 3 s of ARC paced at 200 Hz. The
    publishers never wait in real time; a reader that drains as it goes still gets every
    measurement and command the recorder got."""
    up = start_up(
        "--model", str(identified_model), "--clock", "realtime", "--duration-s", "3",
        timeout_s=120,
    )
    domain = up.domain()
    batches = []
    with live.LiveReader(domain, name="pytest-realtime") as reader:
        while up.proc.poll() is None:
            batches.extend(reader.batches(duration_s=0.2))
        batches.append(reader.poll())
    assert up.wait() == 0, up.output()
    got = live.collect(batches)
    tables = recording.read(up.out, [wire.topic.MEASUREMENT, wire.topic.COMMAND])
    for topic in (wire.topic.MEASUREMENT, wire.topic.COMMAND):
        a = got[topic]
        assert live.lost(a) == 0, topic
        # 3 s at 200 Hz of tracking.
        assert len(a) >= 600, (topic, len(a))
        np.testing.assert_array_equal(
            a["header"]["pub_seq"], tables[topic]["header.pub_seq"], err_msg=topic
        )
        np.testing.assert_array_equal(
            a["header"]["stamp_ns"], tables[topic]["header.stamp_ns"], err_msg=topic
        )
