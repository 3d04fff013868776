"""The recording reader against a real recording (conftest's lockstep tracking run): every table
has the rows and values ``frsba export`` gives from the same file, and a file cut short is
read up to where it ends."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from frsba import recording, wire


@pytest.fixture(scope="module")
def exported(model_run, bin_dir, tmp_path_factory):
    assert model_run.exit_code == 0, model_run.output[-4000:]
    csv = tmp_path_factory.mktemp("export-rec")
    subprocess.run(
        [str(bin_dir / "frsba"), "export", str(model_run.out), "--csv", str(csv)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    return csv


@pytest.fixture(scope="module")
def tables(model_run):
    return recording.read(model_run.out)


def _csv(dir, topic):
    return pd.read_csv(dir / (topic.replace("/", "_") + ".csv"))


@pytest.mark.parametrize("topic", wire.topic.ALL)
def test_every_topic_has_the_rows_and_values_frsba_export_gives(tables, exported, topic):
    rust = _csv(exported, topic)
    if len(rust) == 0:
        assert topic not in tables
        return
    got = tables[topic]
    assert len(got) == len(rust), f"{topic}: Python {len(got)} rows, frsba export {len(rust)}"
    common = [c for c in rust.columns if c in got.columns]
    # Every field of the schema is a column, named as frsba export names it.
    schema_cols = [c for c in got.columns if c != "log_time_ns"]
    assert set(schema_cols) <= set(rust.columns), set(schema_cols) - set(rust.columns)
    assert "header.seq" in common and "header.stamp_ns" in common
    for c in common:
        np.testing.assert_array_equal(got[c].to_numpy(), rust[c].to_numpy(), err_msg=c)
    # The recorder's clock: when each sample arrived, never before it was published.
    assert (got["log_time_ns"] >= got["header.stamp_ns"]).all()


def test_the_log_channel_is_read_as_ros2_log(tables, exported):
    rust = _csv(exported, wire.topic.LOG)
    got = tables.get(wire.topic.LOG, pd.DataFrame())
    assert len(got) == len(rust)
    if len(rust):
        assert list(got["msg"]) == list(rust["msg"].fillna(""))
        assert list(got["name"]) == list(rust["process"])


def test_a_run_directory_and_its_file_read_the_same(model_run, tables):
    one = recording.read(model_run.out / "recording.mcap", [wire.topic.COMMAND])
    pd.testing.assert_frame_equal(one[wire.topic.COMMAND], tables[wire.topic.COMMAND])


def test_a_recording_cut_short_is_read_up_to_where_it_ends(model_run, tables, tmp_path):
    src = model_run.out / "recording.mcap"
    cut = tmp_path / "recording.mcap"
    data = src.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.warns(UserWarning, match="ends after"):
        part = recording.read(cut, [wire.topic.MEASUREMENT])[wire.topic.MEASUREMENT]
    full = tables[wire.topic.MEASUREMENT]
    assert 0 < len(part) < len(full)
    pd.testing.assert_frame_equal(part, full.iloc[: len(part)].reset_index(drop=True))


def test_a_path_without_a_recording_is_named(tmp_path):
    with pytest.raises(recording.RecordingError, match="no recording.mcap in this directory"):
        recording.read(tmp_path)
    shutil.rmtree(tmp_path)
    with pytest.raises(recording.RecordingError, match="no such file or directory"):
        recording.segments(tmp_path)


def test_the_recorders_own_counts_are_the_table_lengths(model_run, tables):
    """The recorder's metadata (``frsba.recorder``: what it received per topic) against the
    tables, and the run's domain (``frsba.run``) against the run directory's."""
    from frsba import run

    meta = recording.metadata(model_run.out)
    received = meta["frsba.recorder"]
    for topic, df in tables.items():
        if topic != wire.topic.LOG:
            assert int(received[f"received.{topic}"]) == len(df), topic
    assert int(received["lost.total"]) == 0
    assert meta["frsba.run"]["domain"] == run.domain_of(model_run.out)
