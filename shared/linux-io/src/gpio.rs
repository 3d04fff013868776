//! Valves on two GPIO lines, switched by a software PWM thread.
//!
//! The valve driver cuts one [`CoilSchedule`] per control window (its safety core in front);
//! on the bridge board a timer executes it, here [`SoftPwm`] does: a thread of its own that
//! sleeps until about [`SPIN_NS`] before the next edge and then spins (yielding the CPU) to the
//! instant, so an edge lands within the scheduler's wake-up latency plus a few µs instead of a
//! sleep's timer slack (50 µs by default, more under load). The edge of `time_s` is at
//! `episode_start_ns + time_s · 1e9` on `CLOCK_MONOTONIC` ([`crate::monotonic_ns`]).
//!
//! What the thread executes is decided by [`SoftPwmCore`], a pure core (time comes in, nothing
//! is read from a clock) that keeps the current and the next window and applies the bridge
//! board's rules (docs/hardware.md): a window is accepted while it is not over and fits after
//! the queued ones; inside a window the coils follow its edges; after it, they hold its final
//! state, until `watchdog_periods` periods after its start, when both go off. So a valve-driver
//! loop that stalls, deadlocks or dies without its process dying leaves no coil on for longer
//! than `watchdog_periods` periods (10 ms at the default 2 and 200 Hz).
//!
//! What the thread cannot do: outlive its process. After SIGKILL (or a panic that aborts) the
//! kernel closes the line request and releases the lines; a released line's level is then up
//! to the GPIO chip and its driver (many keep the last value driven, some fall back to an
//! input). A coil that was on can stay on. Real rigs therefore need a pull-down on each MOSFET
//! gate (so a floating or input pin means off) and, for an unattended rig, an external
//! watchdog — which is what the bridge board is for. `README.md` has the wiring.
//!
//! Lines are behind the [`Lines`] trait: [`GpioLines`] over the character device
//! (`gpiocdev`), [`FakeLines`] for tests, which records every write with its instant.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use frsba_valve::CoilSchedule;
use gpiocdev::line::{Value, Values};

use crate::monotonic_ns;

mod schedule;

pub use schedule::{Rejected, SoftPwmCore, SoftPwmStats, Step};

/// The consumer name the lines are requested under (what `gpioinfo` shows as their owner).
pub const CONSUMER: &str = "frsba-valve-driver";

/// How long before an edge the thread stops sleeping and starts spinning, ns.
///
/// A sleep on Linux ends 50 µs (timer slack) to a few hundred µs late on a loaded machine; 200
/// µs of spinning covers the usual case at the cost of one core for 200 µs per edge (at most
/// a few edges per 5 ms window: a few % of a core).
pub const SPIN_NS: u64 = 200_000;

/// The largest watchdog the bridge protocol accepts, periods; the same bound here.
pub const MAX_WATCHDOG_PERIODS: u8 = 50;

// ---------------------------------------------------------------------------------------------
// Lines

/// A write to the valve lines failed.
#[derive(Debug, thiserror::Error)]
#[error("cannot set the valve lines {lines} to {active:?}")]
pub struct LinesError {
    /// Which lines (e.g. `/dev/gpiochip0 lines 17, 27`).
    pub lines: String,
    /// The values that were being written (`true` = coil energized).
    pub active: [bool; 2],
    #[source]
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

/// The two valve lines, index 0 charging valve, 1 exhaust valve.
pub trait Lines: Send + 'static {
    /// Drive both lines at once: `active[v]` = coil `v` energized. Polarity (active-low) is the
    /// implementation's business.
    fn set(&mut self, active: [bool; 2]) -> Result<(), LinesError>;
}

/// Why the GPIO lines could not be requested.
#[derive(Debug, thiserror::Error)]
pub enum GpioError {
    #[error("lines = {0:?}: the two valves need two different lines")]
    SameLine([u32; 2]),
    #[error("cannot request lines {offsets:?} of {} as outputs for {CONSUMER}", chip.display())]
    Request {
        chip: PathBuf,
        offsets: [u32; 2],
        #[source]
        source: gpiocdev::Error,
    },
}

/// Two output lines of one GPIO chip through the character device (`/dev/gpiochipN`).
pub struct GpioLines {
    request: gpiocdev::Request,
    offsets: [u32; 2],
    /// Both offsets, allocated once: `Values::set` on a present offset updates in place.
    values: Values,
    label: String,
}

impl fmt::Debug for GpioLines {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GpioLines")
            .field("lines", &self.label)
            .finish_non_exhaustive()
    }
}

impl GpioLines {
    /// Request lines `offsets` (charging, exhaust) of `chip` as outputs under [`CONSUMER`],
    /// both inactive from the request on. With `active_low` the kernel inverts them: active
    /// (coil on) drives the pin low, for drivers that switch on a low input.
    pub fn open(
        chip: impl AsRef<Path>,
        offsets: [u32; 2],
        active_low: bool,
    ) -> Result<Self, GpioError> {
        if offsets[0] == offsets[1] {
            return Err(GpioError::SameLine(offsets));
        }
        let chip = chip.as_ref();
        let mut builder = gpiocdev::Request::builder();
        builder
            .on_chip(chip)
            .with_consumer(CONSUMER)
            .with_lines(&offsets);
        if active_low {
            builder.as_active_low();
        }
        // The request itself sets the initial value: no instant with the line active.
        builder.as_output(Value::Inactive);
        let request = builder.request().map_err(|source| GpioError::Request {
            chip: chip.to_path_buf(),
            offsets,
            source,
        })?;
        let mut values = Values::default();
        values
            .set(offsets[0], Value::Inactive)
            .set(offsets[1], Value::Inactive);
        Ok(Self {
            request,
            offsets,
            values,
            label: format!("{} lines {}, {}", chip.display(), offsets[0], offsets[1]),
        })
    }
}

impl Lines for GpioLines {
    fn set(&mut self, active: [bool; 2]) -> Result<(), LinesError> {
        for v in 0..2 {
            self.values.set(self.offsets[v], Value::from(active[v]));
        }
        self.request
            .set_values(&self.values)
            .map_err(|source| LinesError {
                lines: self.label.clone(),
                active,
                source: Box::new(source),
            })
    }
}

impl Drop for GpioLines {
    /// Both inactive before the request is released: a released line keeps whatever level
    /// its chip gives it, often the last one driven.
    fn drop(&mut self) {
        // Dropping: nobody is left to take the error; the pull-downs are the fallback.
        let _ = self.set([false; 2]);
    }
}

/// One write to [`FakeLines`]: when (`CLOCK_MONOTONIC`, ns) and what.
pub type FakeWrite = (u64, [bool; 2]);

/// Lines for tests: records every write with its instant, and can be told to fail.
///
/// Clones share the record, so a test keeps one while [`SoftPwm`] owns the other.
#[derive(Debug, Clone)]
pub struct FakeLines {
    writes: Arc<Mutex<Vec<FakeWrite>>>,
    /// Writes that succeed before every further one fails (`usize::MAX`: never fail).
    fail_after: Arc<AtomicUsize>,
}

impl Default for FakeLines {
    fn default() -> Self {
        Self::new()
    }
}

impl FakeLines {
    /// Lines that accept every write.
    pub fn new() -> Self {
        Self {
            // Room for minutes of edges, so the soft-PWM thread does not allocate in a test.
            writes: Arc::new(Mutex::new(Vec::with_capacity(1 << 16))),
            fail_after: Arc::new(AtomicUsize::new(usize::MAX)),
        }
    }

    /// Lines whose writes fail after `n` successful ones (a chip unplugged, a driver error).
    pub fn failing_after(n: usize) -> Self {
        let lines = Self::new();
        lines.fail_after.store(n, Ordering::Relaxed);
        lines
    }

    /// Every successful write so far, in order.
    pub fn writes(&self) -> Vec<FakeWrite> {
        lock(&self.writes).clone()
    }

    /// The values of the last successful write.
    pub fn last(&self) -> Option<[bool; 2]> {
        lock(&self.writes).last().map(|w| w.1)
    }
}

impl Lines for FakeLines {
    fn set(&mut self, active: [bool; 2]) -> Result<(), LinesError> {
        let now = monotonic_ns();
        let mut writes = lock(&self.writes);
        if writes.len() >= self.fail_after.load(Ordering::Relaxed) {
            return Err(LinesError {
                lines: "fake lines".to_owned(),
                active,
                source: "injected failure".into(),
            });
        }
        writes.push((now, active));
        Ok(())
    }
}

/// Lock, taking over a mutex poisoned by a panicking holder: the data are plain values that
/// stay consistent, and the lines must still be switched off after a panic.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

// ---------------------------------------------------------------------------------------------
// The thread

/// Where the soft-PWM thread runs. Both optional, and neither needs root unless asked for
/// more than the default (a negative nice value needs `CAP_SYS_NICE`).
///
/// A real-time policy (`SCHED_FIFO`) has no safe wrapper in the crates frsba uses, and this
/// crate has no `unsafe`: start the valve driver under `chrt -f 50 …` instead, and every
/// thread it creates, this one included, inherits the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Placement {
    /// Pin the thread to this CPU (ideally one kept free of other work, `isolcpus=`).
    pub cpu: Option<usize>,
    /// The thread's nice value (−20 highest, 19 lowest).
    pub nice: Option<i32>,
}

/// How a [`SoftPwm`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SoftPwmConfig {
    /// Periods without a window after which both coils go off, 1..=50 (the bridge board's
    /// `watchdog_periods`; 2 holds the last window for one period, as the safety core holds a
    /// command).
    pub watchdog_periods: u8,
    /// Where the thread runs.
    pub placement: Placement,
}

impl Default for SoftPwmConfig {
    fn default() -> Self {
        Self {
            watchdog_periods: 2,
            placement: Placement::default(),
        }
    }
}

/// Why the soft PWM could not start or a call failed.
#[derive(Debug, thiserror::Error)]
pub enum SoftPwmError {
    #[error("watchdog_periods = {0}: must lie in [1, {MAX_WATCHDOG_PERIODS}]")]
    WatchdogPeriods(u8),
    #[error("cannot pin the soft-PWM thread to cpu {0}: no such cpu")]
    NoSuchCpu(usize),
    #[error("cannot pin the soft-PWM thread to cpu {cpu}")]
    Pin {
        cpu: usize,
        #[source]
        source: rustix::io::Errno,
    },
    #[error("cannot set the soft-PWM thread's nice value to {nice}")]
    Nice {
        nice: i32,
        #[source]
        source: rustix::io::Errno,
    },
    #[error("cannot start the soft-PWM thread")]
    Spawn(#[source] std::io::Error),
    #[error(transparent)]
    Rejected(#[from] Rejected),
    #[error(transparent)]
    Lines(#[from] LinesError),
    #[error("the soft PWM stopped after a line write failed (reported before)")]
    Stopped,
}

/// A line error the thread met, until a caller has been told.
#[derive(Debug)]
enum Fault {
    None,
    Pending(LinesError),
    Reported,
}

struct State<L> {
    core: SoftPwmCore,
    lines: L,
    /// What the lines show, as last written (`None`: unknown, after a failed write).
    applied: Option<[bool; 2]>,
    fault: Fault,
    shutdown: bool,
    stats: SoftPwmStats,
}

impl<L: Lines> State<L> {
    /// Write `active` unless the lines show it already; `Ok(true)` when it wrote. On a
    /// failure: try both off, drop the windows, latch the fault (the thread stops switching;
    /// [`check`](Self::check) hands the error on) and return `Err`.
    fn write(&mut self, active: [bool; 2]) -> Result<bool, ()> {
        if self.applied == Some(active) {
            return Ok(false);
        }
        match self.lines.set(active) {
            Ok(()) => {
                self.applied = Some(active);
                Ok(true)
            }
            Err(e) => {
                self.applied = None;
                // Best effort: the lines just failed, but off is the only safe try left.
                if active != [false; 2] && self.lines.set([false; 2]).is_ok() {
                    self.applied = Some([false; 2]);
                }
                self.core.all_off();
                if matches!(self.fault, Fault::None) {
                    self.fault = Fault::Pending(e);
                }
                Err(())
            }
        }
    }

    /// The pending fault as the caller's error, once; `Stopped` afterwards.
    fn check(&mut self) -> Result<(), SoftPwmError> {
        match std::mem::replace(&mut self.fault, Fault::Reported) {
            Fault::None => {
                self.fault = Fault::None;
                Ok(())
            }
            Fault::Pending(e) => Err(SoftPwmError::Lines(e)),
            Fault::Reported => Err(SoftPwmError::Stopped),
        }
    }
}

struct Shared<L> {
    state: Mutex<State<L>>,
    /// Wakes the thread when the windows change (submit, all_off, begin_episode) or on drop.
    wake: Condvar,
}

/// The software PWM: a thread that executes coil schedules on two [`Lines`].
///
/// Calls from the valve driver (`begin_episode`, `submit`, `all_off`) take a mutex that the
/// thread holds only to decide and write, never while it sleeps or spins; each wakes the
/// thread, so a new window or an `all_off` takes effect at once. `all_off` writes the lines
/// itself before it returns.
pub struct SoftPwm<L: Lines> {
    shared: Arc<Shared<L>>,
    thread: Option<JoinHandle<()>>,
}

impl<L: Lines> fmt::Debug for SoftPwm<L> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SoftPwm")
            .field("stats", &self.stats())
            .finish_non_exhaustive()
    }
}

impl<L: Lines> SoftPwm<L> {
    /// Switch both lines off and start the thread (`frsba-soft-pwm`), placed as `config`
    /// says; a placement that fails stops it again and is returned.
    pub fn start(lines: L, config: SoftPwmConfig) -> Result<Self, SoftPwmError> {
        let core = SoftPwmCore::new(config.watchdog_periods)?;
        let mut state = State {
            core,
            lines,
            applied: None,
            fault: Fault::None,
            shutdown: false,
            stats: SoftPwmStats::default(),
        };
        if state.write([false; 2]).is_err() {
            state.check()?;
        }
        let shared = Arc::new(Shared {
            state: Mutex::new(state),
            wake: Condvar::new(),
        });
        let (placed_tx, placed_rx) = std::sync::mpsc::sync_channel(1);
        let thread_shared = Arc::clone(&shared);
        let placement = config.placement;
        let thread = std::thread::Builder::new()
            .name("frsba-soft-pwm".to_owned())
            .spawn(move || {
                let placed = place(placement);
                let ok = placed.is_ok();
                // The receiver waits for this; if it is gone, start() is gone too.
                let _ = placed_tx.send(placed);
                if ok {
                    run(&thread_shared);
                }
            })
            .map_err(SoftPwmError::Spawn)?;
        let pwm = Self {
            shared,
            thread: Some(thread),
        };
        match placed_rx.recv() {
            Ok(Ok(())) => Ok(pwm),
            Ok(Err(e)) => Err(e),
            // The thread ended before it said anything: it panicked in `place`.
            Err(_) => Err(SoftPwmError::Stopped),
        }
    }

    /// Start an episode at `start_ns` on `CLOCK_MONOTONIC` (usually a little in the future, so
    /// the first window can be handed over before it starts): both coils off now, queued
    /// windows dropped, schedule times count from `start_ns`.
    pub fn begin_episode(&self, start_ns: u64) -> Result<(), SoftPwmError> {
        let mut s = lock(&self.shared.state);
        s.check()?;
        s.core.begin_episode(start_ns);
        let written = s.write([false; 2]);
        self.shared.wake.notify_one();
        match written {
            Ok(_) => Ok(()),
            Err(()) => s.check(),
        }
    }

    /// Hand over the schedule of one control window (the current one or the next). Fails with
    /// the thread's line error if one happened since the last call.
    pub fn submit(&self, schedule: &CoilSchedule) -> Result<(), SoftPwmError> {
        let mut s = lock(&self.shared.state);
        s.check()?;
        s.core.submit(monotonic_ns(), schedule)?;
        self.shared.wake.notify_one();
        Ok(())
    }

    /// Both coils off, written before this returns; queued windows dropped (the next submitted
    /// window switches again).
    pub fn all_off(&self) -> Result<(), SoftPwmError> {
        let mut s = lock(&self.shared.state);
        s.core.all_off();
        // Written even after a fault: off is always worth another try.
        s.applied = None;
        let written = s.write([false; 2]);
        self.shared.wake.notify_one();
        match written {
            Ok(_) => Ok(()),
            Err(()) => s.check(),
        }
    }

    /// The thread's line error, if one happened since the last call (once; then
    /// [`SoftPwmError::Stopped`] on every call).
    pub fn check(&self) -> Result<(), SoftPwmError> {
        lock(&self.shared.state).check()
    }

    /// Windows accepted and rejected, watchdog trips, and the thread's edge timing.
    pub fn stats(&self) -> SoftPwmStats {
        let s = lock(&self.shared.state);
        let core = s.core.stats();
        SoftPwmStats {
            accepted: core.accepted,
            rejected: core.rejected,
            watchdog_trips: core.watchdog_trips,
            ..s.stats
        }
    }
}

impl<L: Lines> Drop for SoftPwm<L> {
    /// Both lines off (by the thread on its way out, and here again in case it died), thread
    /// joined.
    fn drop(&mut self) {
        lock(&self.shared.state).shutdown = true;
        self.shared.wake.notify_one();
        if let Some(thread) = self.thread.take() {
            // A panic of the thread has nothing to add here: the lines are switched off below.
            let _ = thread.join();
        }
        let mut s = lock(&self.shared.state);
        s.applied = None;
        // Nobody to report to; the thread's own exit wrote off already in the normal case.
        let _ = s.write([false; 2]);
    }
}

/// Apply `placement` to the calling thread.
fn place(placement: Placement) -> Result<(), SoftPwmError> {
    if let Some(cpu) = placement.cpu {
        if cpu >= rustix::thread::CpuSet::MAX_CPU {
            return Err(SoftPwmError::NoSuchCpu(cpu));
        }
        let mut set = rustix::thread::CpuSet::new();
        set.set(cpu);
        rustix::thread::sched_setaffinity(None, &set)
            .map_err(|source| SoftPwmError::Pin { cpu, source })?;
    }
    if let Some(nice) = placement.nice {
        // Linux's nice value is per thread: PRIO_PROCESS with a thread id sets only this one.
        rustix::process::setpriority_process(Some(rustix::thread::gettid()), nice)
            .map_err(|source| SoftPwmError::Nice { nice, source })?;
    }
    Ok(())
}

/// The thread: decide and write under the lock; sleep on the condvar (woken by every change)
/// until [`SPIN_NS`] before the next event, then spin without the lock to the instant.
fn run<L: Lines>(shared: &Shared<L>) {
    let mut s = lock(&shared.state);
    // The instant the thread last waited for, to measure how late its write came.
    let mut due_ns: Option<u64> = None;
    loop {
        if s.shutdown {
            break;
        }
        if !matches!(s.fault, Fault::None) {
            // Stopped switching: only all_off and drop write from here on.
            s = shared.wake.wait(s).unwrap_or_else(PoisonError::into_inner);
            continue;
        }
        let now = monotonic_ns();
        let step = s.core.step(now);
        match s.write(step.active) {
            Ok(true) => {
                if let Some(due) = due_ns.filter(|&d| d <= now) {
                    let late = now - due;
                    s.stats.timed_writes += 1;
                    s.stats.late_ns_total += late;
                    s.stats.late_ns_max = s.stats.late_ns_max.max(late);
                }
            }
            Ok(false) => {}
            Err(()) => continue,
        }
        let Some(next) = step.next_event_ns else {
            due_ns = None;
            s = shared.wake.wait(s).unwrap_or_else(PoisonError::into_inner);
            continue;
        };
        // Measured against this instant whether the thread reaches it by spinning or wakes
        // past it (a sleep that overran the spin margin: the case the margin is for).
        due_ns = Some(next);
        let now = monotonic_ns();
        if next <= now {
            // Due already (the decision took that long). Let a waiting caller in first, so no
            // run of due events can keep all_off or drop from the lock.
            drop(s);
            std::thread::yield_now();
            s = lock(&shared.state);
            continue;
        }
        let remaining = next - now;
        if remaining > SPIN_NS {
            // Until SPIN_NS before the event; a change (submit, all_off, drop) ends the wait
            // early, and either way the loop decides again from the state it finds.
            s = shared
                .wake
                .wait_timeout(s, Duration::from_nanos(remaining - SPIN_NS))
                .unwrap_or_else(PoisonError::into_inner)
                .0;
            continue;
        }
        drop(s);
        while monotonic_ns() < next {
            std::thread::yield_now();
        }
        s = lock(&shared.state);
    }
    s.applied = None;
    // Leaving: nobody reads a failure now, and drop() tries once more.
    let _ = s.write([false; 2]);
}

#[cfg(test)]
mod tests {
    use super::schedule::instant_ns;
    use super::*;
    use frsba_valve::PwmGenerator;

    const MS: u64 = 1_000_000;
    const PERIOD_NS: u64 = 5 * MS;

    fn generator() -> PwmGenerator {
        PwmGenerator::new(60.0, 200.0).unwrap()
    }

    // --- the thread, on fake lines ------------------------------------------------------

    /// Poll `done` every ms for up to 5 s (a guard against a hang, not a timing assertion).
    fn eventually(what: &str, mut done: impl FnMut() -> bool) {
        for _ in 0..5000 {
            if done() {
                return;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        panic!("{what}: not within 5 s");
    }

    /// The combined coil states the schedules ask for, as (instant, state) changes.
    fn expected_changes(start: u64, schedules: &[CoilSchedule], wp: u64) -> Vec<FakeWrite> {
        let mut changes: Vec<FakeWrite> = vec![];
        let push = |at: u64, s: [bool; 2], changes: &mut Vec<FakeWrite>| match changes.last_mut() {
            Some(last) if last.0 == at => last.1 = s,
            _ => changes.push((at, s)),
        };
        let mut previous_start: Option<u64> = None;
        for s in schedules {
            let w_start = instant_ns(start, s.t_start_s);
            // Windows missing for the watchdog's periods (the feeder was late): off between.
            if let Some(p) = previous_start
                && w_start > p + wp * PERIOD_NS
            {
                push(p + wp * PERIOD_NS, [false; 2], &mut changes);
            }
            previous_start = Some(w_start);
            let mut state = s.initial_on;
            push(w_start, state, &mut changes);
            let mut events: Vec<(u64, usize, bool)> = (0..2)
                .flat_map(|v| {
                    s.valve_edges(v)
                        .iter()
                        .map(move |e| (instant_ns(start, e.time_s), v, e.on))
                })
                .collect();
            events.sort_by_key(|e| e.0);
            for (at, v, on) in events {
                state[v] = on;
                push(at, state, &mut changes);
            }
        }
        if let Some(last) = schedules.last() {
            let w_start = instant_ns(start, last.t_start_s);
            push(w_start + wp * PERIOD_NS, [false; 2], &mut changes);
        }
        changes.dedup_by(|b, a| a.1 == b.1);
        changes
    }

    fn desired_at(changes: &[FakeWrite], t: u64) -> [bool; 2] {
        changes
            .iter()
            .take_while(|c| c.0 <= t)
            .last()
            .map_or([false; 2], |c| c.1)
    }

    /// One second of real schedules on the fake: every write shows a state the schedules asked
    /// for between the previous write and this one (whatever the timing), the last one is off,
    /// and the edge error is printed (not asserted: this machine is shared).
    #[test]
    fn executes_schedules_on_time_and_reports_the_edge_error() {
        let lines = FakeLines::new();
        let pwm = SoftPwm::start(lines.clone(), SoftPwmConfig::default()).unwrap();
        let mut gen_ = generator();
        let n = 200u64;
        let duty = |k: u64| {
            [
                0.2 + 0.6 * ((k / 10) % 2) as f64,
                0.5 + 0.4 * ((k / 13) % 2) as f64,
            ]
        };
        let schedules: Vec<CoilSchedule> = (0..n).map(|k| gen_.window(k, duty(k))).collect();
        let start = monotonic_ns() + 20 * MS;
        pwm.begin_episode(start).unwrap();
        let mut accepted = vec![];
        pwm.submit(&schedules[0]).unwrap();
        accepted.push(schedules[0]);
        for k in 1..n as usize {
            // Hand window k over once window k − 1 has started, as a valve driver would.
            let at = start + (k as u64 - 1) * PERIOD_NS + PERIOD_NS / 5;
            let now = monotonic_ns();
            if at > now {
                std::thread::sleep(Duration::from_nanos(at - now));
            }
            if pwm.submit(&schedules[k]).is_ok() {
                accepted.push(schedules[k]);
            }
        }
        let end = start + (n + 2) * PERIOD_NS;
        eventually("the watchdog after the last window", || {
            monotonic_ns() > end && lines.last() == Some([false; 2])
        });
        let stats = pwm.stats();
        drop(pwm);
        let writes = lines.writes();
        let expected = expected_changes(start, &accepted, 2);
        assert_eq!(writes.last().unwrap().1, [false; 2]);
        // begin_episode's write of off comes first; later ones must each be explained.
        let mut previous = writes[0].0;
        for &(t, state) in &writes[1..] {
            let explained = desired_at(&expected, t) == state
                || expected
                    .iter()
                    .any(|c| (previous..=t).contains(&c.0) && c.1 == state)
                || desired_at(&expected, previous) == state;
            assert!(
                explained,
                "write {state:?} at {t} is not what the schedules asked for"
            );
            previous = t;
        }
        // Edge error: for each expected change, the first write at or after it, when that
        // write shows the change's state (else the change was overtaken: counted).
        let mut errors: Vec<u64> = vec![];
        let mut overtaken = 0;
        for c in &expected {
            match writes.iter().find(|w| w.0 >= c.0) {
                Some(w) if w.1 == c.1 => errors.push(w.0 - c.0),
                _ => overtaken += 1,
            }
        }
        errors.sort_unstable();
        let pct = |p: f64| errors[((errors.len() - 1) as f64 * p) as usize] as f64 / 1e3;
        let mean = errors.iter().sum::<u64>() as f64 / errors.len() as f64 / 1e3;
        println!(
            "soft PWM edge error on FakeLines over {} edges ({} windows accepted of {n}, {} \
             rejected, {overtaken} edges overtaken): mean {mean:.1} µs, median {:.1} µs, p99 \
             {:.1} µs, max {:.1} µs; thread's own: {} timed writes, mean {:.1} µs, max {:.1} µs",
            errors.len(),
            accepted.len(),
            stats.rejected,
            pct(0.5),
            pct(0.99),
            pct(1.0),
            stats.timed_writes,
            stats.late_ns_total as f64 / stats.timed_writes.max(1) as f64 / 1e3,
            stats.late_ns_max as f64 / 1e3,
        );
        assert!(errors.len() > 100, "{} edges matched", errors.len());
        assert_eq!(stats.watchdog_trips, 1);
    }

    #[test]
    fn watchdog_switches_off_a_stalled_driver_not_before_its_time() {
        let lines = FakeLines::new();
        let pwm = SoftPwm::start(lines.clone(), SoftPwmConfig::default()).unwrap();
        let start = monotonic_ns() + 10 * MS;
        pwm.begin_episode(start).unwrap();
        pwm.submit(&CoilSchedule::constant(0.0, 0.005, [true, false]))
            .unwrap();
        // The driver stalls: no more windows.
        eventually("watchdog off", || {
            lines.writes().len() >= 3 && lines.last() == Some([false; 2])
        });
        let writes = lines.writes();
        assert_eq!(writes[1].1, [true, false]);
        assert!(writes[1].0 >= start, "on before the window started");
        assert_eq!(writes[2].1, [false, false]);
        assert!(
            writes[2].0 >= start + 2 * PERIOD_NS,
            "off {} ns after start, before the watchdog's 2 periods",
            writes[2].0 - start
        );
        assert_eq!(pwm.stats().watchdog_trips, 1);
    }

    #[test]
    fn all_off_is_written_before_it_returns_and_stays() {
        let lines = FakeLines::new();
        let pwm = SoftPwm::start(lines.clone(), SoftPwmConfig::default()).unwrap();
        pwm.begin_episode(monotonic_ns()).unwrap();
        // Long windows of both coils on (a 1 s window is a valid schedule here).
        pwm.submit(&CoilSchedule::constant(0.0, 1.0, [true; 2]))
            .unwrap();
        pwm.submit(&CoilSchedule::constant(1.0, 2.0, [true; 2]))
            .unwrap();
        eventually("coils on", || lines.last() == Some([true; 2]));
        pwm.all_off().unwrap();
        assert_eq!(lines.last(), Some([false; 2]));
        let n = lines.writes().len();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(lines.writes().len(), n, "the thread switched on again");
        assert_eq!(lines.last(), Some([false; 2]));
    }

    #[test]
    fn drop_switches_off() {
        let lines = FakeLines::new();
        let pwm = SoftPwm::start(lines.clone(), SoftPwmConfig::default()).unwrap();
        pwm.begin_episode(monotonic_ns()).unwrap();
        pwm.submit(&CoilSchedule::constant(0.0, 10.0, [true, false]))
            .unwrap();
        eventually("coil on", || lines.last() == Some([true, false]));
        drop(pwm);
        assert_eq!(lines.last(), Some([false; 2]));
    }

    #[test]
    fn a_failed_write_stops_the_thread_and_is_reported_once() {
        // start() writes off (begin_episode finds it off already); the first "on" fails.
        let lines = FakeLines::failing_after(1);
        let pwm = SoftPwm::start(lines.clone(), SoftPwmConfig::default()).unwrap();
        pwm.begin_episode(monotonic_ns()).unwrap();
        pwm.submit(&CoilSchedule::constant(0.0, 10.0, [true, false]))
            .unwrap();
        let mut first = None;
        eventually("the fault reported", || match pwm.check() {
            Ok(()) => false,
            Err(e) => {
                first = Some(e.to_string());
                true
            }
        });
        let first = first.unwrap();
        assert!(
            first.contains("fake lines") && first.contains("[true, false]"),
            "{first}"
        );
        assert!(matches!(pwm.check(), Err(SoftPwmError::Stopped)));
        assert!(matches!(
            pwm.submit(&CoilSchedule::constant(10.0, 10.005, [true; 2])),
            Err(SoftPwmError::Stopped)
        ));
        assert_eq!(
            lines.writes().iter().filter(|w| w.1 != [false; 2]).count(),
            0
        );
    }

    #[test]
    fn placement_is_optional_and_its_errors_are_named() {
        let cpu = rustix::thread::sched_getcpu();
        let placed = SoftPwmConfig {
            placement: Placement {
                cpu: Some(cpu),
                nice: Some(5),
            },
            ..SoftPwmConfig::default()
        };
        drop(SoftPwm::start(FakeLines::new(), placed).unwrap());
        let bad = SoftPwmConfig {
            placement: Placement {
                cpu: Some(100_000),
                nice: None,
            },
            ..SoftPwmConfig::default()
        };
        let lines = FakeLines::new();
        let err = SoftPwm::start(lines.clone(), bad).unwrap_err();
        assert!(err.to_string().contains("cpu 100000"), "{err}");
        assert_eq!(
            lines.last(),
            Some([false; 2]),
            "off even when the start fails"
        );
        let bad = SoftPwmConfig {
            watchdog_periods: 0,
            ..SoftPwmConfig::default()
        };
        assert!(matches!(
            SoftPwm::start(FakeLines::new(), bad),
            Err(SoftPwmError::WatchdogPeriods(0))
        ));
    }

    #[test]
    fn gpio_request_errors_name_the_chip_and_lines() {
        let err = GpioLines::open("/dev/frsba-no-such-gpiochip", [17, 27], false).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("/dev/frsba-no-such-gpiochip"), "{msg}");
        assert!(msg.contains("[17, 27]"), "{msg}");
        assert!(matches!(
            GpioLines::open("/dev/gpiochip0", [4, 4], false),
            Err(GpioError::SameLine([4, 4]))
        ));
    }
}
