"""A controller written in Python in the controller's slot of frsba's pipeline.

Subclass :class:`Controller` (``start(episode)``, ``step(k, measurement) -> duties``) and hand
it to :func:`main`::

    from frsba.controller import Controller, main

    class Bang(Controller):
        def step(self, k, m):
            e = m.reference[0] - m.angle_deg
            return (0.5, 0.0) if e > 1 else (0.0, 0.5) if e < -1 else (0.0, 0.0)

    if __name__ == "__main__":
        raise SystemExit(main(Bang))

:func:`serve` does what the Rust controller's loop does (``frsba_pipeline::chain::answer_each``):
it follows the episodes on ``frsba/run/episode`` (the last one comes from the topic's history,
so a controller started mid-run joins the running episode), answers every measurement of a
tracking episode in order with one ``CommandSample`` (a repeated measurement gets the last
answer again without stepping the controller, an older one is dropped, a measurement of an
episode not applied yet is held for it), rings the valve driver's and the orchestrator's
doorbells, and blocks on its own ``controller`` doorbell, which the sensor rings — so a
lockstep chain waits for it and a real-time one paces it. Other episodes (identification,
relay, bench, staircase) are left to the Rust controller (``--episodes identification``). It
prints ``ready`` once its ports are open (process-compose's ``ready_log_line``) and ends
cleanly on SIGINT/SIGTERM, on an emergency stop on ``frsba/run/stop``, and when its parent dies
(as the Rust services, it asks for SIGTERM then).

The reference θd, θ̇d, θ̈d, θd⁽³⁾ of the episode's trajectory comes from the Rust core:
``frsba trajectory NAME --samples N --csv -`` (T4 is a clipped multi-sine designed there), read
once per trajectory and length and kept (:class:`References`).

What the valve driver still enforces, whatever a Python controller sends: see
``docs/python.md`` ("Writing a controller").
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import signal
import subprocess
import sys
import tomllib
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import numpy as np

from . import run, wire
from .bus import IDLE_WAIT_S, Bus, monotonic_ns

#: How often a busy loop looks at the stop topic, s (a rung doorbell does not look every time).
CHECK_EVERY_S = 0.02
#: Samples of a not-yet-applied episode a loop holds (as ``Ordered::MAX_HELD``).
MAX_HELD = 64

_REPO = Path(__file__).resolve().parents[2]


class ControllerError(RuntimeError):
    """A setting, a file or the episode is not usable; the message names it."""


# -- configuration --------------------------------------------------------------------------


def default_config_dir() -> Path:
    """``$FRSBA_CONFIG``, else ``./config`` when it holds study.toml, else the checkout's."""
    env = os.environ.get("FRSBA_CONFIG")
    if env:
        return Path(env)
    here = Path("config")
    return here if (here / "study.toml").is_file() else _REPO / "config"


def load_toml(path: Path) -> dict:
    """A TOML file; errors name the file (and tomllib's line and column)."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError as e:
        raise ControllerError(f"{path}: no such file") from e
    except tomllib.TOMLDecodeError as e:
        raise ControllerError(f"{path}: not valid TOML: {e}") from e
    except OSError as e:
        raise ControllerError(f"{path}: cannot read: {e}") from e


def number(table: dict, path: Path, field: str, low: float, high: float) -> float:
    """``table[field]`` (dotted: ``timing.sample_hz``) as a float in ``[low, high]``; an error
    names the file, the field and the value."""
    value = table
    for part in field.split("."):
        if not isinstance(value, dict) or part not in value:
            raise ControllerError(f"{path}: {field}: missing")
        value = value[part]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ControllerError(f"{path}: {field} = {value!r}: not a number")
    v = float(value)
    if not (math.isfinite(v) and low <= v <= high):
        raise ControllerError(f"{path}: {field} = {value!r}: must be in [{low}, {high}]")
    return v


def sample_hz_of(config_dir: Path) -> float:
    """The control rate (study.toml ``[timing] sample_hz``), as the Rust services read it."""
    path = config_dir / "study.toml"
    return number(load_toml(path), path, "timing.sample_hz", 1.0, 10_000.0)


# -- the reference ---------------------------------------------------------------------------


class Reference:
    """A trajectory sampled by the Rust core: columns ``k``, ``t_s``, ``angle_deg``,
    ``rate_dps``, ``accel_dps2``, ``jerk_dps3`` (numpy arrays) at ``sample_hz``."""

    COLUMNS = ("k", "t_s", "angle_deg", "rate_dps", "accel_dps2", "jerk_dps3")

    def __init__(self, name: str, sample_hz: float, table: np.ndarray):
        self.name = name
        self.sample_hz = sample_hz
        self.table = table
        for i, c in enumerate(self.COLUMNS):
            setattr(self, c, table[:, i])

    def __len__(self) -> int:
        return len(self.table)

    def at(self, k: int, time_s: float) -> tuple[float, float, float, float]:
        """θd, θ̇d, θ̈d, θd⁽³⁾ at the measurement's ``time_s`` (what the Rust controller stage
        samples the trajectory at): row ``k`` when the measurement is on the grid, as on the
        simulated rig (bit for bit the core's values); else linear interpolation between rows."""
        n = len(self.table)
        if 0 <= k < n and self.t_s[k] == time_s:
            return tuple(float(x) for x in self.table[k, 2:])
        x = time_s * self.sample_hz
        i = min(max(int(math.floor(x)), 0), n - 2)
        f = min(max(x - i, 0.0), 1.0)
        row = self.table[i, 2:] * (1.0 - f) + self.table[i + 1, 2:] * f
        return tuple(float(v) for v in row)


def find_frsba(explicit: Optional[str] = None) -> Path:
    """The ``frsba`` tool: ``explicit``, ``$FRSBA_BIN_DIR/frsba`` (``frsba up`` sets it), the
    checkout's ``target/release/frsba``, or ``frsba`` on PATH."""
    candidates = []
    if explicit:
        candidates.append(Path(explicit))
    if os.environ.get("FRSBA_BIN_DIR"):
        candidates.append(Path(os.environ["FRSBA_BIN_DIR"]) / "frsba")
    candidates.append(_REPO / "target" / "release" / "frsba")
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    import shutil

    on_path = shutil.which("frsba")
    if on_path:
        return Path(on_path)
    tried = ", ".join(str(c) for c in candidates)
    raise ControllerError(
        f"no frsba tool (tried {tried} and PATH): build it (cargo build --release -p frsba) "
        "or pass --frsba PATH"
    )


class References:
    """Trajectories from ``frsba trajectory``, read once per name and kept (a shorter request
    is a slice of a longer table already read)."""

    def __init__(self, frsba: Path, config_dir: Path, sample_hz: float):
        self.frsba = frsba
        self.config_dir = config_dir
        self.sample_hz = sample_hz
        self._tables: dict[str, Reference] = {}

    def get(self, name: str, n_samples: Optional[int] = None) -> Reference:
        key = name.upper()
        have = self._tables.get(key)
        if have is not None and (n_samples is None or len(have) >= n_samples):
            if n_samples is None or n_samples == len(have):
                return have
            return Reference(have.name, have.sample_hz, have.table[:n_samples])
        ref = self._load(name, n_samples)
        self._tables[key] = ref
        return ref

    def _load(self, name: str, n_samples: Optional[int]) -> Reference:
        cmd = [str(self.frsba), "trajectory", name, "--config", str(self.config_dir), "--csv", "-"]
        if n_samples is not None:
            cmd += ["--samples", str(n_samples)]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        except OSError as e:
            raise ControllerError(f"cannot run {self.frsba}: {e}") from e
        if done.returncode != 0:
            why = done.stderr.strip().splitlines()
            raise ControllerError(
                f"{' '.join(cmd)}: {why[-1] if why else f'exit status {done.returncode}'}"
            )
        lines = done.stdout.splitlines()
        if not lines or lines[0].split(",") != list(Reference.COLUMNS):
            raise ControllerError(f"{' '.join(cmd)}: unexpected header {lines[:1]}")
        table = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
        if table.ndim != 2 or table.shape[1] != len(Reference.COLUMNS) or len(table) < 2:
            raise ControllerError(f"{' '.join(cmd)}: {len(lines) - 1} rows, need at least 2")
        return Reference(name, self.sample_hz, table)

    def preload(self, names: Sequence[str]) -> None:
        """Read these trajectories now (at their own duration), so the first tracking episode
        does not wait for the tool."""
        for n in names:
            self.get(n)


def trajectory_names(config_dir: Path) -> list[str]:
    """The trajectories of trajectories.toml (its tables with a ``kind``)."""
    doc = load_toml(config_dir / "trajectories.toml")
    return [k for k, v in doc.items() if isinstance(v, dict) and "kind" in v]


# -- what a controller sees and returns -----------------------------------------------------


@dataclass(frozen=True)
class Episode:
    """A tracking episode as the controller gets it (the wire sample is ``sample``)."""

    id: int
    trajectory: str
    n_samples: int
    seed: int
    realtime: bool
    #: Real time: CLOCK_MONOTONIC of sample 0, ns.
    start_ns: int
    #: The relay-tuned PID gains the orchestrator sends (kp %/deg, ki %/(deg·s), kd %·s/deg).
    pid_gains: tuple[float, float, float]
    #: The controller the episode names (``wire.ControllerCode``), or None for an unknown code.
    controller: Optional[wire.ControllerCode]
    sample_hz: float
    reference: Reference
    sample: wire.EpisodeSample

    @property
    def sample_time_s(self) -> float:
        return 1.0 / self.sample_hz


@dataclass(frozen=True)
class Measurement:
    """Sample ``k`` of the sensor service, with the reference at its time."""

    k: int
    time_s: float
    angle_deg: float
    rate_dps: float
    chamber_kpa: float
    supply_kpa: float
    #: θd, θ̇d, θ̈d, θd⁽³⁾ at ``time_s`` (deg, deg/s, deg/s², deg/s³).
    reference: tuple[float, float, float, float]
    sample: wire.MeasurementSample


@dataclass
class Command:
    """What :meth:`Controller.step` may return instead of the bare duties: the mode (default:
    from the duties) and the diagnostics the command carries (recorded and plotted)."""

    duty: tuple[float, float]
    mode: Optional[int] = None
    desired_pressure_kpa: float = 0.0
    s1: float = 0.0
    s2: float = 0.0
    gamma_hat: tuple[float, ...] = (0.0,) * 5


def mode_of(duty: Sequence[float]) -> int:
    """The working mode of two duties, as ``signed_duty_output``: charge when the charging
    valve is driven, exhaust when the exhaust valve is, hold when neither."""
    if duty[0] > 0.0:
        return wire.MODE_CHARGE
    if duty[1] > 0.0:
        return wire.MODE_EXHAUST
    return wire.MODE_HOLD


def sample_time_ns(k: int, sample_hz: float) -> int:
    """k · Ts in ns, rounded as the Rust ``header()`` rounds it (half away from zero)."""
    return int(math.floor(k / sample_hz * 1e9 + 0.5))


class Controller:
    """Override :meth:`step` (and :meth:`start` for per-episode state)."""

    def start(self, episode: Episode) -> Optional[bool]:
        """A tracking episode begins (also when the controller joins one mid-run). Return False
        to leave it unanswered."""
        return None

    def step(self, k: int, m: Measurement) -> Union[Sequence[float], Command]:
        """The duties (charging, exhaust), each 0..=1, for window ``k``, or a :class:`Command`."""
        raise NotImplementedError

    def commands(self, episode: Episode, m: Measurement, out) -> list[wire.CommandSample]:
        """The samples that answer ``m``: one command for window ``m.k`` by default. A test
        overrides this to send what a broken controller would."""
        return [command_sample(episode, m, out)]


def command_sample(episode: Episode, m: Measurement, out) -> wire.CommandSample:
    """The ``CommandSample`` answering ``m`` (``command_to_wire``): header of sample k of the
    episode from the controller, ``measurement_seq`` k, duties, mode, the reference used."""
    c = out if isinstance(out, Command) else Command(duty=tuple(out))
    if len(c.duty) != 2:
        raise ControllerError(f"step returned {len(c.duty)} duties, expected 2")
    s = wire.CommandSample()
    h = s.header
    h.seq = m.k
    h.sample_time_ns = sample_time_ns(m.k, episode.sample_hz)
    h.episode = episode.id
    h.source_id = int(wire.SourceId.CONTROLLER)
    h.stamp_ns = monotonic_ns()
    s.measurement_seq = m.k
    s.duty[0], s.duty[1] = float(c.duty[0]), float(c.duty[1])
    s.desired_pressure_kpa = c.desired_pressure_kpa
    s.s1, s.s2 = c.s1, c.s2
    for i, g in enumerate(c.gamma_hat[:5]):
        s.gamma_hat[i] = g
    for i, r in enumerate(m.reference):
        s.reference[i] = r
    s.mode = mode_of(s.duty) if c.mode is None else int(c.mode)
    return s


# -- the loop -------------------------------------------------------------------------------


class _Ordered:
    """An inbox whose samples are handled in episode order (``chain::Ordered``)."""

    def __init__(self, inbox):
        self.inbox = inbox
        self.early: deque = deque()
        self.ready: deque = deque()

    def next_sample(self):
        if self.ready:
            return self.ready.popleft()
        return self.inbox.receive()

    def hold(self, s) -> None:
        if len(self.early) == MAX_HELD:
            self.early.popleft()
        self.early.append(s)

    def applied(self, episode: Optional[int], revealing=None) -> None:
        held, self.early = self.early, deque()
        self.ready.extend(s for s in held if s.header.episode == episode)
        if revealing is not None:
            self.ready.append(revealing)


class _Stop:
    """SIGINT/SIGTERM seen (the handlers only set this)."""

    def __init__(self):
        self.requested = False
        self.why = ""

    def __call__(self, signum, _frame):
        self.requested = True
        self.why = signal.Signals(signum).name


def _log(text: str, episode: Optional[int] = None) -> None:
    where = f" episode={episode}" if episode is not None else ""
    try:
        print(f"controller{where}: {text}", file=sys.stderr, flush=True)
    except (BrokenPipeError, ValueError):
        pass  # the launcher is gone: nothing to tell


def _ask_sigterm_when_parent_dies() -> None:
    """PR_SET_PDEATHSIG, as ``stop_with_parent``: a killed launcher takes this process down on
    its clean path."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        parent = os.getppid()
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGTERM)
    except (OSError, AttributeError):
        pass


@dataclass
class _Run:
    episode: Episode
    #: (k answered last, its samples)
    last: Optional[tuple[int, list]] = None


def serve(
    bus: Bus,
    controller: Controller,
    references: References,
    sample_hz: float,
    stop: Optional[_Stop] = None,
    ready: Callable[[], None] = lambda: print("ready", flush=True),
) -> str:
    """Answer the tracking episodes of ``bus``'s domain until a stop; returns why it stopped."""
    stop = stop or _Stop()
    episodes = bus.inbox(wire.topic.EPISODE, wire.EpisodeSample)
    stops = bus.inbox(wire.topic.STOP, wire.StopSample)
    out = bus.outbox(
        wire.topic.COMMAND,
        wire.CommandSample,
        [wire.names.VALVE_DRIVER, wire.names.ORCHESTRATOR],
    )
    doorbell = bus.doorbell(wire.names.CONTROLLER)
    # The measurements last: a controller that joins a real-time run mid-episode then finds
    # no backlog queued while its other ports were made (tens of ms of publisher set-up).
    inbox = _Ordered(bus.inbox(wire.topic.MEASUREMENT, wire.MeasurementSample))
    ready()

    def newest() -> Optional[wire.EpisodeSample]:
        e = episodes.latest()
        if e is not None:
            out.set_lossless(e.clock != wire.CLOCK_REALTIME)
        return e

    def begin(e: wire.EpisodeSample) -> Optional[_Run]:
        if e.kind != wire.EpisodeKind.TRACKING or e.n_samples == 0:
            return None
        name = wire.text_of(e.trajectory)
        try:
            code = wire.ControllerCode(e.controller)
        except ValueError:
            code = None
        ep = Episode(
            id=e.header.episode,
            trajectory=name,
            n_samples=e.n_samples,
            seed=e.seed,
            realtime=e.clock == wire.CLOCK_REALTIME,
            start_ns=e.start_ns,
            pid_gains=(e.pid_gains[0], e.pid_gains[1], e.pid_gains[2]),
            controller=code,
            sample_hz=sample_hz,
            reference=references.get(name, e.n_samples),
            sample=e,
        )
        if controller.start(ep) is False:
            _log("tracking episode left unanswered by the controller", ep.id)
            return None
        _log(
            f"tracking {name} ({e.n_samples} samples, "
            f"{'real time' if ep.realtime else 'lockstep'}) with {type(controller).__name__}",
            ep.id,
        )
        return _Run(ep)

    current: Optional[_Run] = None
    last_check = 0.0
    while True:
        rung = doorbell.wait(IDLE_WAIT_S)
        if stop.requested:
            return f"{stop.why}: stopped"
        now = monotonic_ns() * 1e-9
        if not rung or now - last_check >= CHECK_EVERY_S:
            last_check = now
            s = stops.latest()
            if s is not None:
                return f"emergency stop ({wire.text_of(s.reason)}): stopped"
        e = newest()
        if e is not None:
            current = begin(e)
            inbox.applied(current.episode.id if current else None)
        while (m := inbox.next_sample()) is not None:
            episode = m.header.episode
            if current is None or current.episode.id != episode:
                e = newest()
                if e is not None:
                    current = begin(e)
                    inbox.applied(current.episode.id if current else None, m)
                    continue
            if current is None or current.episode.id != episode:
                inbox.hold(m)
                continue
            k = m.header.seq
            if current.last is not None and current.last[0] >= k:
                if current.last[0] == k:
                    for c in current.last[1]:
                        out.send(c)
                continue
            ep = current.episode
            meas = Measurement(
                k=k,
                time_s=m.time_s,
                angle_deg=m.angle_deg,
                rate_dps=m.rate_dps,
                chamber_kpa=m.chamber_kpa,
                supply_kpa=m.supply_kpa,
                reference=ep.reference.at(k, m.time_s),
                sample=m,
            )
            answer = controller.commands(ep, meas, controller.step(k, meas))
            for c in answer:
                out.send(c)
            current.last = (k, answer)


def parse_args(argv: Optional[Sequence[str]], description: str) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=description)
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--domain",
        default=os.environ.get("FRSBA_DOMAIN"),
        help="iceoryx2 domain of the run (default: $FRSBA_DOMAIN, set by frsba up)",
    )
    where.add_argument("--run-dir", type=Path, help="a running frsba up's run directory")
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="configuration directory (default: $FRSBA_CONFIG, ./config, the checkout's)",
    )
    p.add_argument("--frsba", help="the frsba tool (default: $FRSBA_BIN_DIR/frsba, …)")
    p.add_argument(
        "--cpu",
        type=int,
        default=int(os.environ["FRSBA_CPU"]) if os.environ.get("FRSBA_CPU") else None,
        help="pin to this CPU (default: $FRSBA_CPU; frsba up sets it in lockstep)",
    )
    return p.parse_args(argv)


def main(
    make: Callable[[argparse.Namespace, Path], Controller],
    argv: Optional[Sequence[str]] = None,
    description: str = "A Python controller on frsba's bus.",
) -> int:
    """Parse the command line, join the run's domain and :func:`serve` the controller that
    ``make(args, config_dir)`` builds (a :class:`Controller` subclass works: it is called with
    no arguments if it takes none). Returns the exit status; an error is one line on stderr."""
    args = parse_args(argv, description)
    os.umask(0o077)
    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    _ask_sigterm_when_parent_dies()
    try:
        domain = run.domain_of(args.run_dir) if args.run_dir else args.domain
        if not domain:
            raise ControllerError(
                "no domain: pass --domain NAME or --run-dir DIR, or set FRSBA_DOMAIN"
            )
        if args.cpu is not None:
            try:
                os.sched_setaffinity(0, {args.cpu})
            except (OSError, ValueError) as e:
                raise ControllerError(f"--cpu {args.cpu}: cannot pin: {e}") from e
        config_dir = args.config or default_config_dir()
        hz = sample_hz_of(config_dir)
        controller = _build(make, args, config_dir)
        refs = References(find_frsba(args.frsba), config_dir, hz)
        refs.preload(trajectory_names(config_dir))
        with Bus(domain, wire.names.CONTROLLER) as bus:
            why = serve(bus, controller, refs, hz, stop)
        _log(why)
        return 0
    except (ControllerError, run.RunError) as e:
        _log(f"error: {e}")
        return 1
    except Exception as e:  # a port failed (BusError) or the controller raised
        _log(f"error: {type(e).__name__}: {e}")
        return 1


def _build(make, args, config_dir: Path) -> Controller:
    if isinstance(make, type) and issubclass(make, Controller):
        import inspect

        if len(inspect.signature(make).parameters) == 0:
            return make()
    return make(args, config_dir)
