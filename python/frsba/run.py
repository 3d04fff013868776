"""The iceoryx2 domain of a running frsba run, and joining it from Python.

Every run lives in its own iceoryx2 domain: the Rust processes set iceoryx2's
``config.global.prefix`` to the domain's name (``shared/wire/src/bus.rs``, ``Bus::join``), so
two runs never see each other's samples. ``frsba up`` names its domain
``frsba_up_<pid>_<nanos>`` and writes it, one line, to ``RUN_DIR/domain`` before it starts any
process; :func:`join` makes a node in that domain with the same settings.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

#: The file of a run directory that names the run's domain (``frsba up`` writes it).
DOMAIN_FILE = "domain"

# As the Rust side accepts a domain (tools/frsba/src/stop.rs, `domain_of`).
_DOMAIN_CHARS = re.compile(r"^[A-Za-z0-9_.\-]+$")
# `frsba_wire::domain::unique_domain`: frsba_<tag>_<pid>_<9 digits of nanoseconds>.
_UNIQUE_DOMAIN = re.compile(r"\bfrsba_[A-Za-z0-9_]*?_\d+_\d{9}(?![0-9])")
_RUN_DIRECTORY_LINE = re.compile(r"frsba up: run directory (.+)$", re.MULTILINE)


class RunError(Exception):
    """A run directory, a domain name or a log that does not name a run."""


def check_domain(domain: str, where: str = "domain") -> str:
    """``domain`` if it is a usable domain name, else a :class:`RunError` naming ``where``."""
    if not domain or not _DOMAIN_CHARS.match(domain):
        raise RunError(f"{where}: `{domain}` is not a domain name (letters, digits, - _ . only)")
    return domain


def domain_of(run_dir: str | os.PathLike) -> str:
    """The domain of the run whose directory is ``run_dir`` (``frsba up --out DIR``)."""
    path = Path(run_dir) / DOMAIN_FILE
    try:
        text = path.read_text()
    except OSError as e:
        raise RunError(
            f"{path}: cannot read the run's domain (is it a run directory of `frsba up`?): {e}"
        ) from e
    return check_domain(text.strip(), str(path))


def wait_for_domain(run_dir: str | os.PathLike, timeout_s: float = 30.0) -> str:
    """The domain of ``run_dir`` as soon as ``frsba up`` has written it.

    ``frsba up`` writes the file before it starts any process, so a reader that waits for it
    and joins at once is there before the first sample.
    """
    path = Path(run_dir) / DOMAIN_FILE
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            text = path.read_text()
        except FileNotFoundError:
            text = ""
        # A half-written file has no newline yet.
        if text.endswith("\n"):
            return check_domain(text.strip(), str(path))
        if time.monotonic() > deadline:
            raise RunError(f"{path}: no domain written within {timeout_s} s")
        time.sleep(0.01)


def domain_from_output(text: str) -> str:
    """The domain of a run from what ``frsba up`` printed (its stderr, or ``launcher.log``).

    A domain name in the text (``frsba_up_<pid>_<nanos>``, as the launcher prints it when it
    removes a run's files) is taken first; otherwise the ``frsba up: run directory DIR`` line,
    whose directory names the domain in its ``domain`` file.
    """
    m = _UNIQUE_DOMAIN.search(text)
    if m:
        return m.group(0)
    d = _RUN_DIRECTORY_LINE.search(text)
    if d:
        return domain_of(d.group(1).strip())
    raise RunError(
        "no domain in the output: neither a frsba_<tag>_<pid>_<nanos> name nor a "
        "`frsba up: run directory DIR` line"
    )


def config(domain: str, clean_dead_nodes: bool = False):
    """The iceoryx2 configuration of ``domain``, as ``Bus::join`` makes it.

    iceoryx2's global configuration, its prefix set to the domain. ``clean_dead_nodes`` is the
    Rust side's choice of iceoryx2's dead-node cleanup at node creation and service open: a
    chain process that replaces a crashed one (``Bus::new``) cleans up; a reader or a helper
    (``Bus::leaving_dead_nodes``, the sinks) must not — removing a dead recorder's ports before
    its successor subscribed would let lockstep publishers run past what their history keeps.
    """
    import iceoryx2 as iox2

    check_domain(domain)
    # iceoryx2 says at warn level that it runs on its built-in defaults; the Rust side
    # silences the same line.
    iox2.set_log_level(iox2.LogLevel.Error)
    cfg = iox2.config.global_config()
    cfg.global_cfg.prefix = iox2.FileName.new(domain)
    cfg.global_cfg.node.cleanup_dead_nodes_on_creation = clean_dead_nodes
    cfg.global_cfg.service.cleanup_dead_nodes_on_open = clean_dead_nodes
    return cfg


def restrict_management_file(domain: str) -> int:
    """Narrow the domain's iceoryx2 management file in /dev/shm to the owner (0o600).

    What ``frsba_wire::domain::restrict_management_file`` does after every node creation:
    iceoryx2 0.10 makes that one file world-writable, and a run's domain is one user's. A file
    still being initialized (no group/other bits yet) and another user's file are left alone.
    Returns how many files were narrowed.
    """
    n = 0
    try:
        names = os.listdir("/dev/shm")
    except OSError:
        return 0
    for name in names:
        if name.startswith(domain) and name.endswith("global_mgmt"):
            path = os.path.join("/dev/shm", name)
            try:
                if os.stat(path).st_mode & 0o077:
                    os.chmod(path, 0o600)
                    n += 1
            except OSError:
                pass
    return n


def join(domain: str, name: str, clean_dead_nodes: bool = False, handle_signals: bool = False):
    """An iceoryx2 IPC node named ``name`` in ``domain``.

    ``handle_signals=False`` leaves SIGINT to Python (a notebook's interrupt still raises
    ``KeyboardInterrupt``); a service-like process that ends its loop on iceoryx2's
    termination request passes True.
    """
    import iceoryx2 as iox2

    mode = (
        iox2.SignalHandlingMode.HandleTerminationRequests
        if handle_signals
        else iox2.SignalHandlingMode.Disabled
    )
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(name))
        .config(config(domain, clean_dead_nodes))
        .signal_handling_mode(mode)
        .create(iox2.ServiceType.Ipc)
    )
    restrict_management_file(domain)
    return node


def domain_files(domain: str) -> list[str]:
    """Every file of ``domain`` in /dev/shm (iceoryx2's prefix is the domain's name)."""
    try:
        return sorted(n for n in os.listdir("/dev/shm") if n.startswith(domain))
    except OSError:
        return []


def remove_domain(domain: str) -> int:
    """Remove every file of ``domain`` in /dev/shm; only once no process of it is left.

    What an ``OwnedDomain`` does when dropped. Returns how many files were removed.
    """
    n = 0
    for name in domain_files(domain):
        try:
            os.remove(os.path.join("/dev/shm", name))
            n += 1
        except OSError:
            pass
    return n


def unique_domain(tag: str) -> str:
    """A fresh domain name for this process, as ``frsba_wire::domain::unique_domain`` makes it.

    ``frsba_<tag>_<pid>_<nanos>``: ``frsba up``'s sweep of stale domains recognizes it and
    removes its files once this process is gone.
    """
    if not re.match(r"^[A-Za-z0-9_]+$", tag):
        raise RunError(f"tag `{tag}`: letters, digits and _ only")
    return f"frsba_{tag}_{os.getpid()}_{time.time_ns() % 1_000_000_000:09d}"
