"""What the Python controller's tests need of a real pipeline: the binaries, ``frsba up`` under
a watchdog (every child reaped, the domain's files gone), run.json, the launcher's log, the
processes of a run, and a model file identified once per session.

Every ``frsba up`` makes its own iceoryx2 domain (``frsba_up_<pid>_<nanos>``), so these tests
never see each other's samples or another run's.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from frsba import run as frsba_run

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"


class PipelineError(AssertionError):
    """A run that did not do what the test needs; the message holds its output."""


def bin_dir() -> Path:
    """Where the service binaries are (``$FRSBA_BIN_DIR`` or the release build). A missing
    binary is a failure naming the build command, not a skip."""
    d = Path(os.environ.get("FRSBA_BIN_DIR") or REPO / "target" / "release")
    missing = [
        b
        for b in ("frsba", "frsba-controller", "frsba-valve-driver", "frsba-ident")
        if not (d / b).is_file()
    ]
    if missing:
        raise PipelineError(
            f"{d}: no {', '.join(missing)}: build them first "
            "(nice cargo build --release --workspace --bins --tests)"
        )
    return d


def python() -> str:
    """The interpreter the tests run in: the one the Python controller runs in too."""
    return sys.executable


def env(extra: Optional[dict[str, str]] = None) -> dict[str, str]:
    """The environment of a test's ``frsba up``: the tests' interpreter for a Python
    controller, no RUST_LOG of the caller's shell, and ``extra``."""
    e = dict(os.environ)
    e["FRSBA_PYTHON"] = python()
    e.pop("RUST_LOG", None)
    e.update(extra or {})
    return e


class Process:
    """A child started in its own process group, ended and reaped by :meth:`stop` (also on a
    test's failure: use it as a context manager)."""

    def __init__(self, args: Sequence[str], log: Path, environment: Optional[dict] = None):
        self.args = list(args)
        self.log_path = log
        self._log = open(log, "wb")
        self.popen = subprocess.Popen(
            self.args,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=environment or env(),
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.popen.pid

    def wait(self, timeout_s: float) -> int:
        """The exit status, or a :class:`PipelineError` (the process group killed) once
        ``timeout_s`` has passed: the watchdog."""
        try:
            return self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise PipelineError(
                f"{' '.join(self.args)}: still running after {timeout_s} s, killed\n{self.text()}"
            )

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            os.kill(self.popen.pid, sig)

    def stop(self, grace_s: float = 10.0) -> Optional[int]:
        """SIGTERM to the group, SIGKILL after ``grace_s``; reaped either way."""
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.popen.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.popen.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.popen.wait()
        self._log.close()
        return self.popen.returncode

    def text(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.stop()


def up_args(out: Path, *more: str) -> list[str]:
    return [str(bin_dir() / "frsba"), "up", "--config", str(CONFIG), "--out", str(out), *more]


def up(
    out: Path, *more: str, timeout_s: float = 240.0, extra_env: Optional[dict] = None
) -> tuple[int, str]:
    """``frsba up --out OUT MORE…`` to its end under a watchdog: (exit status, its output)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    log = out.parent / f"{out.name}.up.log"
    with Process(up_args(out, *more), log, env(extra_env)) as p:
        rc = p.wait(timeout_s)
        text = p.text()
    cleanup_domain(out)
    return rc, text


def cleanup_domain(out: Path) -> list[str]:
    """Remove what is left of the run's domain in /dev/shm (``frsba up`` removes its own; a
    process of the test that joined it may leave iceoryx2's node counter); returns the names
    that were there."""
    try:
        domain = frsba_run.domain_of(out)
    except frsba_run.RunError:
        return []
    left = frsba_run.domain_files(domain)
    frsba_run.remove_domain(domain)
    return left


def run_json(out: Path) -> dict:
    path = out / "run.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise PipelineError(f"{path}: {e}") from e


def l2_e(out: Path) -> float:
    return float(run_json(out)["indexes"]["L2_e"])


_MODEL: dict[Path, Path] = {}


def model_file(scratch: Path) -> Path:
    """A model file from one lockstep identification (``frsba up --duration-s 1``), made once
    per session: the runs that use it skip identification."""
    if scratch in _MODEL:
        return _MODEL[scratch]
    out = scratch / "model-run"
    rc, text = up(out, "--duration-s", "1", timeout_s=300)
    if rc != 0 or not (out / "model.toml").is_file():
        raise PipelineError(f"identification run failed ({rc}):\n{text}")
    _MODEL[scratch] = out / "model.toml"
    return _MODEL[scratch]


def session_model(tmp_path_factory) -> Path:
    """:func:`model_file` in the session's base directory: one identification for every test
    module of the session. ``$FRSBA_TEST_MODEL`` names one to use instead (repeated runs of a
    test while working on it)."""
    given = os.environ.get("FRSBA_TEST_MODEL")
    if given:
        if not Path(given).is_file():
            raise PipelineError(f"FRSBA_TEST_MODEL={given}: no such file")
        return Path(given)
    scratch = tmp_path_factory.getbasetemp() / "frsba-model"
    scratch.mkdir(exist_ok=True)
    return model_file(scratch)


def children(pid: int) -> list[tuple[int, str]]:
    """The child processes of ``pid``: (pid, the name of their executable)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid != pid:
                continue
            exe = os.path.basename(os.readlink(f"/proc/{entry}/exe"))
        except (OSError, ValueError, IndexError):
            continue
        found.append((int(entry), exe))
    return sorted(found)


def wait_for(what: str, probe, timeout_s: float, every_s: float = 0.05):
    """Poll ``probe()`` until it returns something true; a :class:`PipelineError` naming
    ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        got = probe()
        if got:
            return got
        if time.monotonic() > deadline:
            raise PipelineError(f"no {what} within {timeout_s} s")
        time.sleep(every_s)


def by_seq(table, episode: int):
    """The rows of ``episode`` of a recording's table, one per sample, indexed by sample."""
    rows = table[table["header.episode"] == episode]
    return rows.drop_duplicates("header.seq").set_index("header.seq")


def last_tracking_episode(episodes) -> int:
    """The id of the last tracking episode of a recording's episode table."""
    return int(episodes[episodes["kind"] == 1]["header.episode"].iloc[-1])


_FIELD = re.compile(r"(\w+)=(\S+)")


def refusals(launcher_log: str) -> list[dict[str, int]]:
    """The valve driver's per-episode counters of refused commands (its
    ``commands refused by the safety core`` warnings), one dict per line."""
    found = []
    for line in launcher_log.splitlines():
        if "[valve-driver]" in line and "commands refused by the safety core" in line:
            found.append({k: int(v) for k, v in _FIELD.findall(line) if v.isdigit()})
    return found
