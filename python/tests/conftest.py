"""Fixtures of the Python tests: the release binaries, a fresh iceoryx2 domain per test,
running ``frsba up`` under a watchdog, and one lockstep run shared by the tests that read it.

The binaries come from ``cargo build --release --workspace --bins`` (``tools/test`` builds
every target first); a missing one fails the test with that command.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from frsba import run as frun

REPO = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("FRSBA_BIN_DIR", REPO / "target" / "release"))


def binary(name: str) -> Path:
    """A release binary of the workspace, or the test fails saying how to build it."""
    path = BIN_DIR / name
    if not path.is_file():
        pytest.fail(
            f"{path} is missing: build it first (cargo build --release --workspace --bins)"
        )
    return path


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def bin_dir() -> Path:
    """``target/release`` (or ``FRSBA_BIN_DIR``): where ``frsba`` and the services are."""
    binary("frsba")
    return BIN_DIR


@pytest.fixture(scope="session")
def layout() -> dict:
    """The compiled layout of the Rust wire types (``wire-mirrors --layout-json``)."""
    out = subprocess.run(
        [str(binary("wire-mirrors")), "--layout-json"],
        check=True,
        capture_output=True,
        text=True,
        timeout=60,
    )
    return json.loads(out.stdout)


@pytest.fixture
def domain():
    """A fresh iceoryx2 domain for one test; its files in /dev/shm are removed after it."""
    name = frun.unique_domain("pytest")
    yield name
    frun.remove_domain(name)


@dataclass
class Up:
    """A ``frsba up`` started by :func:`start_up`."""

    proc: subprocess.Popen
    out: Path
    log: Path
    timeout_s: float
    started: float = field(default_factory=time.monotonic)

    def domain(self, timeout_s: float = 30.0) -> str:
        return frun.wait_for_domain(self.out, timeout_s)

    def wait(self) -> int:
        """Its exit code; a run past its watchdog is killed and fails the test."""
        left = self.timeout_s - (time.monotonic() - self.started)
        try:
            return self.proc.wait(timeout=max(left, 0.1))
        except subprocess.TimeoutExpired:
            stop(self.proc)
            pytest.fail(f"frsba up ran longer than {self.timeout_s} s: killed\n{self.output()}")

    def output(self) -> str:
        try:
            return self.log.read_text(errors="replace")[-6000:]
        except OSError:
            return ""


def stop(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM (``frsba up`` then stops its processes on their clean path), then SIGKILL of
    its whole process group; always reaped."""
    if proc.poll() is not None:
        return
    try:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()


def popen_up(bin_dir: Path, args: list[str], out: Path, log: Path) -> subprocess.Popen:
    """``frsba up ARGS --out OUT`` in its own process group (so :func:`stop` reaches all of
    it), stdout and stderr into ``log``."""
    with open(log, "wb") as f:
        return subprocess.Popen(
            [str(bin_dir / "frsba"), "up", *args, "--out", str(out)],
            cwd=REPO,
            stdin=subprocess.DEVNULL,
            stdout=f,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


@pytest.fixture
def start_up(bin_dir, tmp_path_factory):
    """``start_up(*args, timeout_s=...)``: ``target/release/frsba up ARGS --out DIR`` in its
    own process group, output in ``DIR/up.log``. Every run started is stopped and reaped at
    the end of the test, and its domain's /dev/shm files removed."""
    started: list[Up] = []
    watchdogs: list[threading.Timer] = []

    def start(*args: str, timeout_s: float = 240.0, out: Path | None = None) -> Up:
        out = out or tmp_path_factory.mktemp("up")
        log = out.parent / f"{out.name}-up.log"
        proc = popen_up(bin_dir, list(args), out, log)
        up = Up(proc, out, log, timeout_s)
        started.append(up)
        # The watchdog: a run that hangs is stopped even if the test blocks elsewhere.
        t = threading.Timer(timeout_s + 5, stop, args=(proc,))
        t.daemon = True
        t.start()
        watchdogs.append(t)
        return up

    yield start
    for t in watchdogs:
        t.cancel()
    for up in started:
        stop(up.proc)
        try:
            frun.remove_domain(frun.domain_of(up.out))
        except frun.RunError:
            pass


@dataclass
class LockstepRun:
    """One ``frsba up --duration-s 1`` in lockstep, with what a Python reader got live."""

    out: Path
    domain: str
    exit_code: int
    #: Structured arrays per topic, every batch the live reader received.
    live: dict
    #: The reader's wall time from the domain file to the run's end, s.
    live_s: float
    output: str


@pytest.fixture(scope="session")
def lockstep_run(bin_dir, tmp_path_factory) -> LockstepRun:
    """A lockstep ``frsba up --duration-s 1`` (identification, then 1 s of ARC on T3) with a
    :class:`frsba.live.LiveReader` joined as soon as the run's domain file exists — before
    any process of the run publishes — and drained until the run has ended."""
    from frsba import live

    out = tmp_path_factory.mktemp("lockstep")
    log = out.parent / "lockstep-up.log"
    timeout_s = 300.0
    proc = popen_up(bin_dir, ["--duration-s", "1", "--seed", "7"], out, log)
    watchdog = threading.Timer(timeout_s, stop, args=(proc,))
    watchdog.daemon = True
    watchdog.start()
    domain = None
    try:
        domain = frun.wait_for_domain(out, 30.0)
        t0 = time.monotonic()
        batches = []
        with live.LiveReader(domain, name="pytest-live") as reader:
            while proc.poll() is None:
                batches.extend(reader.batches(duration_s=0.2))
            # What arrived before the publishers went away.
            batches.append(reader.poll())
        live_s = time.monotonic() - t0
        code = proc.wait(timeout=30)
    finally:
        watchdog.cancel()
        stop(proc)
        if domain:
            frun.remove_domain(domain)
    return LockstepRun(
        out=out,
        domain=domain,
        exit_code=code,
        live=live.collect(batches),
        live_s=live_s,
        output=log.read_text(errors="replace"),
    )


@dataclass
class ModelRun:
    """A short lockstep tracking run with the model the identification run made."""

    out: Path
    exit_code: int
    output: str


@pytest.fixture(scope="session")
def model_run(lockstep_run, bin_dir, tmp_path_factory) -> ModelRun:
    """``frsba up --model <lockstep_run's model.toml> --duration-s 2`` in lockstep: no
    identification, only 2 s of ARC on T3 — a small recording of every topic."""
    assert lockstep_run.exit_code == 0, lockstep_run.output[-4000:]
    out = tmp_path_factory.mktemp("model-run")
    log = out.parent / "model-run-up.log"
    args = ["--model", str(lockstep_run.out / "model.toml"), "--duration-s", "2", "--seed", "3"]
    proc = popen_up(bin_dir, args, out, log)
    try:
        code = proc.wait(timeout=180)
    except subprocess.TimeoutExpired:
        code = -1
    finally:
        stop(proc)
        try:
            frun.remove_domain(frun.domain_of(out))
        except frun.RunError:
            pass
    return ModelRun(out=out, exit_code=code, output=log.read_text(errors="replace"))


@pytest.fixture(scope="session")
def identified_model(lockstep_run) -> Path:
    """The model file the session's lockstep run identified (its ``model.toml``): for tests
    that control with a model and need no identification of their own."""
    assert lockstep_run.exit_code == 0, lockstep_run.output[-4000:]
    return lockstep_run.out / "model.toml"
