//! What every service loop is made of. Each blocks on its doorbell (with a short timeout only to notice
//! termination), applies a new episode before any data, and processes its inbox in order.
//!
//! Three rules make the chain robust to start-up order, restarts and stalls:
//! - **No sample of a newer episode is dropped.** A sample whose episode the service has not
//!   applied yet was published after that episode (the orchestrator publishes an episode
//!   before anything produces its samples), so the episode is in the inbox by then: the
//!   service looks there before it decides the sample is stale ([`Episodes::follow`]).
//! - **Every stage is idempotent.** A stage that receives again the input it answered last
//!   (same episode, same sample) sends the same answer again without stepping its core. In
//!   lockstep, plant-sim re-publishes its current sample while the chain is stalled
//!   ([`STALL_REPUBLISH`]), so a stage that was restarted in the middle of a period gets that
//!   period's input, and the ones before it repeat their answers: the chain resumes from the
//!   sample it stopped at.
//! - **A process that joins a running episode starts from its current sample** (the episode
//!   topic keeps its last sample, delivered to late subscribers).

use core::time::Duration;
use std::time::Instant;

use frsba_wire::fault::Injector;
use frsba_wire::{Bus, Delivery, EpisodeKind, EpisodeSample, Inbox, WireSample, topic};
use iceoryx2::service::Service;

use crate::{EpisodeError, PipelineError};

/// How long a service sleeps on its doorbell before it checks for termination.
pub const IDLE_WAIT: Duration = Duration::from_millis(100);

/// Lockstep: plant-sim publishes its current sample again when no coil schedule came back for
/// this long. A healthy chain answers in tens of µs; only a stage that died (and is being
/// restarted), was stopped, or starves behind a full sink queue takes this long, and the
/// repeat is harmless then: every stage answers a repeated input with its same output.
pub const STALL_REPUBLISH: Duration = Duration::from_millis(500);

/// Decides when a loop looks for a termination request: asking costs a syscall, so a busy
/// chain asks at most every [`Wakes::CHECK_EVERY`], an idle one on every timeout.
#[derive(Debug)]
pub struct Wakes {
    last_check: Instant,
}

impl Default for Wakes {
    fn default() -> Self {
        Self {
            last_check: Instant::now(),
        }
    }
}

impl Wakes {
    const CHECK_EVERY: Duration = Duration::from_millis(20);

    pub fn should_stop<S: Service>(&mut self, bus: &Bus<S>, rung: bool) -> bool {
        if rung && self.last_check.elapsed() < Self::CHECK_EVERY {
            return false;
        }
        self.last_check = Instant::now();
        bus.termination_requested()
    }
}

/// The episode inbox of a service.
#[derive(Debug)]
pub struct Episodes<S: Service> {
    inbox: Inbox<S, EpisodeSample>,
}

impl<S: Service> Episodes<S> {
    pub fn new(bus: &Bus<S>) -> Result<Self, PipelineError> {
        Ok(Self {
            inbox: bus.inbox(topic::EPISODE)?,
        })
    }

    /// The newest episode that arrived, if any. Its clock sets how this process's publishers
    /// treat a full subscriber queue: lockstep waits (nothing is lost, the recorder included),
    /// real time never waits.
    pub fn newest(&self) -> Result<Option<EpisodeSample>, PipelineError> {
        let e = self.inbox.latest()?;
        if let Some(e) = &e {
            frsba_wire::set_delivery(if e.is_realtime() {
                Delivery::Lossy
            } else {
                Delivery::Lossless
            });
        }
        Ok(e)
    }

    /// A sample of episode `sample_episode` arrived while the service runs `current`: if it is
    /// not the current one, the episode it belongs to may be waiting in the inbox (it was
    /// published before the sample). Returns the newest waiting episode, if any, for the
    /// caller to apply before it judges the sample.
    pub fn follow(
        &self,
        current: Option<u64>,
        sample_episode: u64,
    ) -> Result<Option<EpisodeSample>, PipelineError> {
        if current == Some(sample_episode) {
            return Ok(None);
        }
        self.newest()
    }
}

/// An inbox whose samples are handled in episode order. One publish reaches its subscribers
/// one after another (and waits at a full queue on the way), so a fast stage's output can
/// overtake the episode sample on its way to a slower subscriber: a sample of an episode the
/// service has not applied yet is held, and handled first once its episode is applied.
#[derive(Debug)]
pub struct Ordered<S: Service, T: WireSample> {
    inbox: Inbox<S, T>,
    /// Samples of an episode not applied yet (bounded: [`Ordered::MAX_HELD`]).
    early: std::collections::VecDeque<T>,
    /// Samples to handle before the inbox: held ones whose episode came, then the one that
    /// revealed it.
    ready: std::collections::VecDeque<T>,
}

impl<S: Service, T: WireSample> Ordered<S, T> {
    /// More than any overtaking holds (one sample in lockstep, a few periods in real time).
    const MAX_HELD: usize = 64;

    pub fn new(bus: &Bus<S>, topic: &str) -> Result<Self, PipelineError> {
        Ok(Self {
            inbox: bus.inbox(topic)?,
            early: std::collections::VecDeque::new(),
            ready: std::collections::VecDeque::new(),
        })
    }

    /// The next sample to handle.
    pub fn next_sample(&mut self) -> Result<Option<T>, PipelineError> {
        if let Some(s) = self.ready.pop_front() {
            return Ok(Some(s));
        }
        Ok(self.inbox.receive()?)
    }

    /// `s` belongs to an episode not applied (yet).
    pub fn hold(&mut self, s: T) {
        if self.early.len() == Self::MAX_HELD {
            self.early.pop_front();
        }
        self.early.push_back(s);
    }

    /// Episode `id` (None: none) was applied: its held samples come next, then `revealing`
    /// (the sample that made the service look for it); samples of other episodes are dropped.
    pub fn applied(&mut self, id: Option<u64>, revealing: Option<T>) {
        let held = std::mem::take(&mut self.early);
        self.ready
            .extend(held.into_iter().filter(|s| Some(s.header().episode) == id));
        self.ready.extend(revealing);
    }

    /// A sample to handle before the inbox's next one (the one that revealed an episode).
    pub fn push_ready(&mut self, s: T) {
        self.ready.push_back(s);
    }
}

pub fn is_tracking(e: &EpisodeSample) -> bool {
    e.episode_kind() == Ok(EpisodeKind::Tracking)
}

/// An episode a stage has work in: not idle, with samples (an unknown kind is an error of the
/// controller, which must know what to run; the other stages serve its samples).
pub fn runs_something(e: &EpisodeSample) -> bool {
    e.episode_kind() != Ok(EpisodeKind::Idle) && e.n_samples > 0
}

pub fn episode_error(e: &EpisodeSample, source: impl Into<EpisodeError>) -> PipelineError {
    PipelineError::Episode {
        episode: e.header.episode,
        source: source.into(),
    }
}

/// The sample a real-time episode is at now (the window CLOCK_MONOTONIC is in).
pub fn current_window(e: &EpisodeSample, period_ns: u64) -> u64 {
    frsba_wire::monotonic_ns().saturating_sub(e.start_ns) / period_ns
}

/// Print the readiness line process-compose waits for (stdout: it is the launcher's protocol,
/// not a log line).
pub fn announce_ready() {
    frsba_wire::say_stdout!("ready");
    tracing::info!("ports up, waiting for episodes");
}

/// The span of one episode in a service: every event while it runs carries its id.
pub fn episode_span(e: &EpisodeSample) -> tracing::Span {
    let span = tracing::info_span!("episode", episode = e.header.episode);
    span.in_scope(|| {
        tracing::debug!(
            kind = ?e.episode_kind(),
            samples = e.n_samples,
            seed = e.seed,
            realtime = e.is_realtime(),
            "episode applied"
        );
    });
    span
}

/// Block on the doorbell until `due_ns`; the last 1.5 ms are slept on CLOCK_MONOTONIC, since
/// the doorbell's timed wait is not precise to the millisecond. Returns whether it was rung.
pub fn wait_until<S: Service>(
    doorbell: &frsba_wire::Doorbell<S>,
    due_ns: u64,
) -> Result<bool, PipelineError> {
    let now = frsba_wire::monotonic_ns();
    let margin = 1_500_000;
    if due_ns > now + margin {
        return Ok(doorbell.wait(Duration::from_nanos(due_ns - now - margin / 3 * 2))?);
    }
    sleep_until(due_ns);
    Ok(false)
}

/// Sleep (interruptibly, in slices) until CLOCK_MONOTONIC reaches `t_ns`.
pub fn sleep_until(t_ns: u64) {
    loop {
        let now = frsba_wire::monotonic_ns();
        if now >= t_ns {
            return;
        }
        std::thread::sleep(Duration::from_nanos((t_ns - now).min(50_000_000)));
    }
}

/// One episode of a stage that answers each input sample with one output sample (sensor,
/// controller): the stage core, and its last answer.
struct Answering<R, O> {
    span: tracing::Span,
    episode: u64,
    tracking: bool,
    stage: R,
    /// The input sample answered last and the answer: a repeated input gets it again.
    last: Option<(u64, O)>,
}

/// The loop of a chain stage that answers every input sample of `input` with one sample on
/// `output` (rung to `consumers`), in order, episode by episode — the sensor and the
/// controller. `start` builds the stage core for an episode (None: nothing to do in it);
/// `step` runs the core on input sample `k` of episode `episode` and returns the answer (an
/// error ends the loop: a device or a port failed). A
/// repeated input (same episode, same sample) is answered again without stepping the core, an
/// older one is dropped, and `faults` fire before the core steps.
pub fn answer_each<S, I, O, R>(
    bus: &Bus<S>,
    name: &'static str,
    (input, output): (&str, &str),
    consumers: &[&str],
    faults: &mut Injector,
    mut start: impl FnMut(&EpisodeSample) -> Result<Option<R>, PipelineError>,
    mut step: impl FnMut(&mut R, u64, u64, &I) -> Result<O, PipelineError>,
) -> Result<(), PipelineError>
where
    S: Service,
    I: WireSample,
    O: WireSample,
{
    let episodes = Episodes::new(bus)?;
    let mut inbox = Ordered::<S, I>::new(bus, input)?;
    let out = bus.outbox::<O>(output, consumers)?;
    let doorbell = bus.doorbell(name)?;
    announce_ready();
    let mut begin = |e: &EpisodeSample| -> Result<Option<Answering<R, O>>, PipelineError> {
        Ok(start(e)?.map(|stage| Answering {
            span: episode_span(e),
            episode: e.header.episode,
            tracking: is_tracking(e),
            stage,
            last: None,
        }))
    };
    let mut run: Option<Answering<R, O>> = None;
    let mut wakes = Wakes::default();
    while !wakes.should_stop(bus, doorbell.wait(IDLE_WAIT)?) {
        if let Some(e) = episodes.newest()? {
            run = begin(&e)?;
            inbox.applied(run.as_ref().map(|r| r.episode), None);
        }
        while let Some(sample) = inbox.next_sample()? {
            let episode = sample.header().episode;
            if let Some(e) = episodes.follow(run.as_ref().map(|r| r.episode), episode)? {
                run = begin(&e)?;
                inbox.applied(run.as_ref().map(|r| r.episode), Some(sample));
                continue;
            }
            let Some(r) = run.as_mut().filter(|r| r.episode == episode) else {
                inbox.hold(sample);
                continue;
            };
            let k = sample.header().seq;
            if let Some((answered, last)) = r.last.filter(|(answered, _)| *answered >= k) {
                if answered == k {
                    out.send(last)?;
                }
                continue;
            }
            let _episode = r.span.enter();
            let _sample = tracing::trace_span!("sample", k).entered();
            faults.at_sample(name, r.episode, r.tracking, k);
            let answer = step(&mut r.stage, r.episode, k, &sample)?;
            out.send(answer)?;
            r.last = Some((k, answer));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::header;
    use frsba_wire::{RawSample, SourceId};

    /// A sample that overtook its episode (published after it, received before it) is held
    /// and handled once the episode is applied, before what came after it; samples of other
    /// episodes are dropped then. (Services dropped it as "another episode's", and the chain
    /// stalled.)
    #[test]
    fn a_sample_that_overtook_its_episode_is_held_for_it() {
        type S = iceoryx2::service::ipc_threadsafe::Service;
        let domain = frsba_wire::OwnedDomain::new("ordered");
        let bus = Bus::<S>::new(domain.name(), "stage").unwrap();
        let mut raw = Ordered::<S, RawSample>::new(&bus, topic::RAW).unwrap();
        let out = bus.outbox::<RawSample>(topic::RAW, &[]).unwrap();
        let sample = |episode, k| RawSample {
            header: header(k, episode, 200.0, SourceId::PlantSim),
            ..RawSample::default()
        };
        // Episode 7 is not applied yet: its sample 0 and a stale one of episode 6 arrive.
        out.send(sample(7, 0)).unwrap();
        out.send(sample(6, 99)).unwrap();
        for _ in 0..2 {
            let s = raw.next_sample().unwrap().unwrap();
            raw.hold(s);
        }
        assert!(raw.next_sample().unwrap().is_none());
        // Episode 7 applied, revealed by its sample 1: 0 comes first, then 1; 6's is gone.
        raw.applied(Some(7), Some(sample(7, 1)));
        let order: Vec<(u64, u64)> = std::iter::from_fn(|| raw.next_sample().unwrap())
            .map(|s| (s.header.episode, s.header.seq))
            .collect();
        assert_eq!(order, [(7, 0), (7, 1)]);
    }
}
