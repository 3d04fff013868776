//! Ports over iceoryx2, generic in the transport (`ipc::Service` across processes,
//! `local::Service` within one).
//!
//! Wake-ups use doorbells: every process that consumes samples owns one event service,
//! `frsba/wake/<name>`, and every [`Outbox`] that feeds it rings that doorbell after each sample.
//! A process therefore blocks on exactly one listener ([`Doorbell::wait`]) and then drains its
//! inboxes — no busy polling, and an idle pipeline uses no CPU.
//!
//! All services of one run live in one iceoryx2 domain (`config.global.prefix`), so two runs
//! (or two tests) never see each other's samples.

use core::cell::Cell;
use core::fmt::Debug;
use core::sync::atomic::{AtomicU8, Ordering};
use core::time::Duration;

use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::Service;

use crate::WireSample;

/// Samples a subscriber's queue holds (20 s at 200 Hz). What happens when it is full is the
/// [`Delivery`] of the moment.
pub const SUBSCRIBER_BUFFER: usize = 4096;

/// What a publisher does when a subscriber's queue is full. Services never overwrite: the
/// topics are created without iceoryx2's safe overflow, so a full queue is a decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Delivery {
    /// Lockstep (simulated time): the publisher waits until the subscriber has made room, so
    /// every subscriber — the recorder and the viewer too — gets every sample, and the chain runs
    /// at the pace of its slowest consumer. A subscriber that has not drained for
    /// [`LOSSLESS_PATIENCE`] is taken for dead and loses that sample (its `pub_seq` shows it).
    ///
    /// One limit, iceoryx2's: a subscriber is connected to a new publisher at its next receive.
    /// Until then the publisher cannot wait for it (there is no receiver yet), so a burst that
    /// overflows the queue before the subscriber's first poll is lost. Publishers that burst
    /// (`ident`'s fit records) are therefore created long before they publish.
    Lossless = 0,
    /// Real time: the publisher never waits; a subscriber whose queue is full loses the new
    /// sample, and counts the loss from the jump in `pub_seq`.
    Lossy = 1,
}

/// How long a lossless publisher waits for a full subscriber: longer than any starvation a
/// loaded machine imposes on a live one (the orchestrator, a sink), and longer than the
/// orchestrator's own stall timeout (10 s), so a dead subscriber in lockstep ends the run with
/// that message instead of silently losing samples.
pub const LOSSLESS_PATIENCE: Duration = Duration::from_secs(30);

/// The delivery of this process's publishers; services set it from each episode's clock.
static DELIVERY: AtomicU8 = AtomicU8::new(Delivery::Lossless as u8);

/// Switch every publisher of this process to `d` (takes effect at the next full queue).
pub fn set_delivery(d: Delivery) {
    DELIVERY.store(d as u8, Ordering::Relaxed);
}

/// The delivery in effect.
pub fn delivery() -> Delivery {
    if DELIVERY.load(Ordering::Relaxed) == Delivery::Lossy as u8 {
        Delivery::Lossy
    } else {
        Delivery::Lossless
    }
}

fn on_full_queue(info: &BackpressureInfo) -> BackpressureAction {
    match delivery() {
        Delivery::Lossless if info.elapsed_time < LOSSLESS_PATIENCE => {
            // Give the subscriber's process the CPU (a lockstep pipeline shares one).
            std::thread::yield_now();
            BackpressureAction::Retry
        }
        _ => BackpressureAction::DiscardData,
    }
}
/// Publishers per topic: two, so a replacement controller can start before the old one is gone.
const MAX_PUBLISHERS: usize = 4;
/// Publishers of the log topic: one per process of a run, restarts included.
const LOG_PUBLISHERS: usize = 24;
const MAX_SUBSCRIBERS: usize = 16;
const MAX_NODES: usize = 32;
/// Listeners of an event service (a doorbell is listened to by the process that owns it).
const EVENT_MAX_LISTENERS: usize = 2;
/// Notifiers of an event service: one per publisher that rings it.
const EVENT_MAX_NOTIFIERS: usize = MAX_SUBSCRIBERS;

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("iceoryx2 domain `{domain}`: cannot {action}")]
    Setup {
        domain: String,
        action: &'static str,
        #[source]
        source: Cause,
    },
    #[error("topic `{topic}`: cannot {action}")]
    Port {
        topic: String,
        action: &'static str,
        #[source]
        source: Cause,
    },
    #[error("termination requested")]
    Terminated,
}

/// What iceoryx2 (or the system) answered: its own error, kept whole for the chain of causes.
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

/// `action` (what failed, "create the publisher") on `topic`, for `map_err`.
fn port_error<E: std::error::Error + Send + Sync + 'static>(
    topic: &str,
    action: &'static str,
) -> impl FnOnce(E) -> BusError {
    move |e| BusError::Port {
        topic: topic.to_string(),
        action,
        source: Box::new(e),
    }
}

/// Samples every publisher keeps for subscribers that connect later: one subscriber queue but
/// [`SINK_HEADROOM`].
///
/// A sink (recorder, viewer) that is restarted asks for all of it ([`Bus::sink_inbox`]), so
/// what its predecessor had received but not yet written, and what was published while no sink
/// ran, reaches the successor — in lockstep the publishers wait at the dead sink's full queue,
/// so at most one queue was published since its last read; in real time the history covers
/// about 20 s at 200 Hz. A chain stage that restarts asks for none of it, except the episode in
/// progress ([`Bus::inbox`]): it resumes from the current sample, never from old ones.
pub const HISTORY: usize = SUBSCRIBER_BUFFER - SINK_HEADROOM;

/// The room a restarted sink's queue keeps beside the history it is given (0.64 s at 200 Hz):
/// in real time the publishers do not wait, and a queue filled to the brim by the history would
/// lose what they publish before the sink's first read. In lockstep it is what the history
/// lacks of a dead sink's full queue.
pub const SINK_HEADROOM: usize = 128;

/// What a chain stage's subscriber asks of the history: on the episode topic the last sample,
/// so a service that (re)starts mid-run learns the episode in progress; nothing elsewhere.
fn stage_history_request(topic: &str) -> usize {
    usize::from(topic == crate::topic::EPISODE)
}

/// The doorbell service of a process.
pub fn doorbell_name(process: &str) -> String {
    format!("frsba/wake/{process}")
}

/// Stops the loop of one [`Bus`] from another thread ([`Bus::stop_handle`]).
#[derive(Debug, Clone)]
pub struct StopHandle(std::sync::Arc<core::sync::atomic::AtomicBool>);

impl StopHandle {
    pub fn stop(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// One process's connection to the domain.
#[derive(Debug)]
pub struct Bus<S: Service> {
    node: Node<S>,
    domain: String,
    /// Set once a SIGINT/SIGTERM was seen (iceoryx2 hands each signal out only once), or by a
    /// [`StopHandle`] (a test stopping a loop it runs on a thread).
    stop: std::sync::Arc<core::sync::atomic::AtomicBool>,
}

impl<S: Service> Bus<S> {
    /// Join domain `domain` as node `name`.
    pub fn new(domain: &str, name: &str) -> Result<Self, BusError> {
        // A process that restarts after a crash (a killed controller) removes what its
        // predecessor left, as iceoryx2 does by default when a node is created: its ports stop
        // counting as subscribers a publisher waits for.
        Self::join(domain, name, true)
    }

    /// Join domain `domain` as node `name` and leave every dead node where it is: for a helper
    /// node of a process (its log publisher), which must never remove a dead sink's ports
    /// before that sink's successor has subscribed ([`Bus::for_sink`]) — removed earlier, the
    /// lockstep publishers would stop waiting and run past what their history keeps.
    pub fn leaving_dead_nodes(domain: &str, name: &str) -> Result<Self, BusError> {
        Self::join(domain, name, false)
    }

    fn join(domain: &str, name: &str, clean_dead_nodes: bool) -> Result<Self, BusError> {
        fn setup<E: std::error::Error + Send + Sync + 'static>(
            domain: &str,
            action: &'static str,
        ) -> impl FnOnce(E) -> BusError {
            move |e| BusError::Setup {
                domain: domain.to_string(),
                action,
                source: Box::new(e),
            }
        }
        // iceoryx2 reports at warn level that it runs on its built-in defaults; that is intended.
        set_log_level(LogLevel::Error);
        let mut config = Config::global_config().clone();
        config.global.prefix = FileName::new(domain.as_bytes())
            .map_err(setup(domain, "use the name as a file-name prefix"))?;
        // iceoryx2 also removes dead nodes when a node is created or a service opened.
        config.global.node.cleanup_dead_nodes_on_creation = clean_dead_nodes;
        config.global.service.cleanup_dead_nodes_on_open = clean_dead_nodes;
        let node_name = NodeName::new(name).map_err(setup(domain, "use the process name"))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .create::<S>()
            .map_err(setup(domain, "create the node"))?;
        // iceoryx2 makes the domain's node counter world-writable; a run's domain is one user's.
        crate::domain::restrict_management_file(domain);
        Ok(Self {
            node,
            domain: domain.to_string(),
            stop: std::sync::Arc::default(),
        })
    }

    /// The bus of a service whose loop ends on SIGINT/SIGTERM ([`Bus::termination_requested`]).
    /// iceoryx2 installs its signal handler on the first look at the signals; this looks now,
    /// so a stop request that comes right after the service said `ready`, before its first loop
    /// turn, ends the loop instead of killing the process with a file half written. (A plain
    /// [`Bus::new`] keeps the default actions until that first look: a tool that never looks
    /// still dies on Ctrl-C.)
    ///
    /// The service also asks for SIGTERM when the process that started it dies (a launcher or a
    /// test killed with SIGKILL), so it then stops on its clean path — valves closed, files
    /// finished — instead of running on unsupervised.
    pub fn for_service(domain: &str, name: &str) -> Result<Self, BusError> {
        let bus = Self::new(domain, name)?;
        bus.watch_signals_and_parent()?;
        Ok(bus)
    }

    /// The bus of a sink (recorder, viewer): as [`Bus::for_service`], but it leaves the dead
    /// nodes of the domain for the sink to remove once it has subscribed
    /// ([`Bus::remove_dead_nodes`]). In lockstep the publishers wait at a dead predecessor's
    /// full queue; removed before the successor's subscriptions exist, they would run on with
    /// no sink and publish more than their history keeps; removed after, the successor gets
    /// everything since the dead sink's last read.
    pub fn for_sink(domain: &str, name: &str) -> Result<Self, BusError> {
        let bus = Self::join(domain, name, false)?;
        bus.watch_signals_and_parent()?;
        Ok(bus)
    }

    fn watch_signals_and_parent(&self) -> Result<(), BusError> {
        let domain = &self.domain;
        self.termination_requested();
        stop_with_parent().map_err(|e| BusError::Setup {
            domain: domain.to_string(),
            action: "ask for SIGTERM when the parent dies",
            source: Box::new(e),
        })
    }

    pub fn domain(&self) -> &str {
        &self.domain
    }

    /// iceoryx2's dead-node detection for this bus's domain: see [`remove_dead_nodes`].
    pub fn remove_dead_nodes(&self) -> Vec<String> {
        remove_dead_nodes::<S>(self.node.config())
    }

    pub fn node(&self) -> &Node<S> {
        &self.node
    }

    /// True once SIGINT or SIGTERM arrived or a [`StopHandle`] asked (and from then on: the
    /// answer sticks).
    pub fn termination_requested(&self) -> bool {
        if !self.stop.load(Ordering::Relaxed)
            && matches!(
                self.node.wait(Duration::ZERO),
                Err(NodeWaitFailure::TerminationRequest | NodeWaitFailure::Interrupt)
            )
        {
            self.stop.store(true, Ordering::Relaxed);
        }
        self.stop.load(Ordering::Relaxed)
    }

    /// A handle that stops this bus's loop from another thread, as SIGTERM does a process's
    /// (the loop sees it at its next wake-up: ring its doorbell, or wait for its idle timeout).
    pub fn stop_handle(&self) -> StopHandle {
        StopHandle(self.stop.clone())
    }

    fn service_name(topic: &str) -> Result<ServiceName, BusError> {
        ServiceName::new(topic).map_err(port_error(topic, "use the name as a service name"))
    }

    fn event_notifier(&self, name: &str) -> Result<Notifier<S>, BusError> {
        let service = self
            .node
            .service_builder(&Self::service_name(name)?)
            .event()
            .max_nodes(MAX_NODES)
            .max_notifiers(EVENT_MAX_NOTIFIERS)
            .max_listeners(EVENT_MAX_LISTENERS)
            .open_or_create()
            .map_err(port_error(name, "open the event service"))?;
        service
            .notifier_builder()
            .create()
            .map_err(port_error(name, "create the notifier"))
    }

    /// The publish–subscribe service of `topic`, with the settings every port of it shares.
    fn pubsub_service<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, T, ()>, BusError>
    {
        self.node
            .service_builder(&Self::service_name(topic)?)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .enable_safe_overflow(false)
            .history_size(HISTORY)
            .max_publishers(if topic == crate::topic::LOG {
                LOG_PUBLISHERS
            } else {
                MAX_PUBLISHERS
            })
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(port_error(topic, "open the service"))
    }

    /// A publisher of `T` on `topic` that rings the doorbells of `consumers` after each sample.
    pub fn outbox<T: WireSample>(
        &self,
        topic: &str,
        consumers: &[&str],
    ) -> Result<Outbox<S, T>, BusError> {
        self.outbox_with(topic, consumers, on_full_queue)
    }

    /// A publisher that never waits, whatever the [`Delivery`]: a full subscriber queue loses
    /// the sample (the log, which must never hold a process up).
    pub fn lossy_outbox<T: WireSample>(&self, topic: &str) -> Result<Outbox<S, T>, BusError> {
        self.outbox_with(topic, &[], |_| BackpressureAction::DiscardData)
    }

    fn outbox_with<T: WireSample>(
        &self,
        topic: &str,
        consumers: &[&str],
        on_full: fn(&BackpressureInfo) -> BackpressureAction,
    ) -> Result<Outbox<S, T>, BusError> {
        let service = self.pubsub_service::<T>(topic)?;
        let publisher = service
            .publisher_builder()
            .set_backpressure_handler(on_full)
            .create()
            .map_err(port_error(topic, "create the publisher"))?;
        let doorbells = consumers
            .iter()
            .map(|c| self.event_notifier(&doorbell_name(c)))
            .collect::<Result<_, _>>()?;
        Ok(Outbox {
            topic: topic.to_string(),
            publisher,
            doorbells,
            sent: Cell::new(0),
        })
    }

    /// A subscriber of `T` on `topic` for a chain stage or an orchestrator (wake-ups come
    /// through the process's [`Doorbell`]): of what was published before it connected it gets
    /// only the episode in progress ([`HISTORY`]).
    pub fn inbox<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: &str,
    ) -> Result<Inbox<S, T>, BusError> {
        self.subscribe(topic, stage_history_request(topic))
    }

    /// A subscriber of `T` on `topic` for a sink (recorder, viewer): it gets the last
    /// [`HISTORY`] samples published before it connected, so a restarted sink recovers what its
    /// predecessor received but never wrote. Samples it already holds come again; a sink that
    /// starts a new file keeps them, readers drop the repeats.
    pub fn sink_inbox<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: &str,
    ) -> Result<Inbox<S, T>, BusError> {
        self.subscribe(topic, HISTORY)
    }

    fn subscribe<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: &str,
        history: usize,
    ) -> Result<Inbox<S, T>, BusError> {
        let service = self.pubsub_service::<T>(topic)?;
        let subscriber = service
            .subscriber_builder()
            .history_request(history)
            .create()
            .map_err(port_error(topic, "create the subscriber"))?;
        Ok(Inbox {
            topic: topic.to_string(),
            subscriber,
        })
    }

    /// A ringer of `process`'s doorbell, for a thread of a process whose events are not samples
    /// (the valve driver's reader of the bridge board's port).
    pub fn ringer(&self, process: &str) -> Result<Ringer<S>, BusError> {
        Ok(Ringer {
            name: doorbell_name(process),
            notifier: self.event_notifier(&doorbell_name(process))?,
        })
    }

    /// This process's doorbell.
    pub fn doorbell(&self, process: &str) -> Result<Doorbell<S>, BusError> {
        let name = doorbell_name(process);
        let service = self
            .node
            .service_builder(&Self::service_name(&name)?)
            .event()
            .max_nodes(MAX_NODES)
            .max_notifiers(EVENT_MAX_NOTIFIERS)
            .max_listeners(EVENT_MAX_LISTENERS)
            .open_or_create()
            .map_err(port_error(&name, "open the event service"))?;
        let listener = service
            .listener_builder()
            .create()
            .map_err(port_error(&name, "create the listener"))?;
        Ok(Doorbell { name, listener })
    }
}

/// Publisher + the doorbells of its consumers.
#[derive(Debug)]
pub struct Outbox<S: Service, T: WireSample> {
    topic: String,
    publisher: Publisher<S, T, ()>,
    doorbells: Vec<Notifier<S>>,
    /// Samples sent so far: the next `pub_seq`.
    sent: Cell<u64>,
}

impl<S: Service, T: WireSample> Outbox<S, T> {
    /// Deliver the history to subscribers that connected since the last send.
    pub fn update_connections(&self) -> Result<(), BusError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(port_error(&self.topic, "update the connections"))
    }

    /// Publish a copy of `value`, numbered with this publisher's `pub_seq` and stamped with this
    /// process's id (`source_pid`), and ring every consumer's doorbell.
    pub fn send(&self, mut value: T) -> Result<(), BusError> {
        value.header_mut().pub_seq = self.sent.get();
        value.header_mut().source_pid = std::process::id();
        self.sent.set(self.sent.get() + 1);
        self.publisher
            .send_copy(value)
            .map_err(port_error(&self.topic, "send"))?;
        for d in &self.doorbells {
            d.notify()
                .map_err(port_error(&self.topic, "ring the doorbell"))?;
        }
        Ok(())
    }
}

/// Subscriber of one topic.
#[derive(Debug)]
pub struct Inbox<S: Service, T: Debug + Copy + ZeroCopySend + 'static> {
    topic: String,
    subscriber: Subscriber<S, T, ()>,
}

impl<S: Service, T: Debug + Copy + ZeroCopySend + 'static> Inbox<S, T> {
    /// The oldest unread sample, copied out.
    pub fn receive(&self) -> Result<Option<T>, BusError> {
        Ok(self
            .subscriber
            .receive()
            .map_err(port_error(&self.topic, "receive"))?
            .map(|s| *s))
    }

    /// The oldest unread sample with the id of the publisher port that sent it (a restarted
    /// process is a new publisher, whose `pub_seq` starts again at 0).
    pub fn receive_with_origin(&self) -> Result<Option<(u128, T)>, BusError> {
        Ok(self
            .subscriber
            .receive()
            .map_err(port_error(&self.topic, "receive"))?
            .map(|s| (s.header().publisher_id().value(), *s)))
    }

    /// The newest unread sample, dropping older ones.
    pub fn latest(&self) -> Result<Option<T>, BusError> {
        let mut last = None;
        while let Some(v) = self.receive()? {
            last = Some(v);
        }
        Ok(last)
    }
}

/// Rings one process's doorbell ([`Bus::ringer`]).
#[derive(Debug)]
pub struct Ringer<S: Service> {
    name: String,
    notifier: Notifier<S>,
}

impl<S: Service> Ringer<S> {
    pub fn ring(&self) -> Result<(), BusError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(port_error(&self.name, "ring the doorbell"))
    }
}

/// The event a process blocks on.
#[derive(Debug)]
pub struct Doorbell<S: Service> {
    name: String,
    listener: Listener<S>,
}

impl<S: Service> Doorbell<S> {
    /// Block until rung or `timeout`; returns whether it was rung. All pending rings are
    /// consumed.
    /// A signal (SIGINT, SIGTERM) ends the wait early and counts as not rung; the caller sees
    /// the termination request through [`Bus::termination_requested`].
    pub fn wait(&self, timeout: Duration) -> Result<bool, BusError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            Err(ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(port_error(&self.name, "wait on the doorbell")(e)),
        }
    }
}

/// iceoryx2's dead-node detection: the nodes of the domain of `config` whose process died
/// without cleaning up (killed), by name, after their resources were removed — so their ports
/// stop counting as subscribers a lossless publisher waits for. The orchestrator asks when the
/// chain stalls; a (re)starting service cleans up the same way when it joins.
pub fn remove_dead_nodes<S: Service>(config: &Config) -> Vec<String> {
    use iceoryx2::node::NodeView;
    let mut dead = Vec::new();
    let _ = Node::<S>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let name = view
                .details()
                .as_ref()
                .map_or_else(|| "?".to_string(), |d| d.name().to_string());
            if view.try_remove_stale_resources().is_ok() {
                dead.push(name);
            }
        }
        CallbackProgression::Continue
    });
    dead.sort();
    dead
}

/// SIGTERM to this process when its parent dies; sent at once if the parent is already gone
/// (it died before the request was made). [`Bus::for_service`] asks for it; a job that keeps
/// the default signal actions (`ident`) calls it itself.
pub fn stop_with_parent() -> std::io::Result<()> {
    use rustix::process::{Signal, getpid, getppid, kill_process, set_parent_process_death_signal};
    let parent = getppid();
    set_parent_process_death_signal(Some(Signal::TERM))?;
    if getppid() != parent {
        kill_process(getpid(), Signal::TERM)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MeasurementSample, OwnedDomain, topic};

    fn domain(tag: &str) -> OwnedDomain {
        OwnedDomain::new(&format!("wiretest_{tag}"))
    }

    /// Publish `n` samples while a thread drains slowly; returns (received, lost by pub_seq).
    fn slow_subscriber(tag: &str, d: Delivery, n: u64) -> (u64, u64) {
        let domain = domain(tag);
        let name = domain.name();
        // The subscriber is there first, as the recorder is before a publisher starts.
        let sub_bus = Bus::<iceoryx2::service::ipc_threadsafe::Service>::new(name, "sub").unwrap();
        let inbox = sub_bus
            .inbox::<MeasurementSample>(topic::MEASUREMENT)
            .unwrap();
        let bus = Bus::<iceoryx2::service::ipc_threadsafe::Service>::new(name, "pub").unwrap();
        let out = bus
            .outbox::<MeasurementSample>(topic::MEASUREMENT, &[])
            .unwrap();
        out.send(MeasurementSample::default()).unwrap();
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = done.clone();
        // A lossy publisher's burst is read only once it is over: on a busy machine the
        // publisher can be slower than a reader that drains every 5 ms, and nothing would be
        // lost (the test failed so beside a build). A lossless one must be read meanwhile.
        let sent = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let burst_over = sent.clone();
        let hold = d == Delivery::Lossy;
        let reader = std::thread::spawn(move || {
            let (mut got, mut next, mut lost) = (0u64, 0u64, 0u64);
            loop {
                let mut any = false;
                while let Some(m) = inbox.receive().unwrap() {
                    lost += m.header.pub_seq - next;
                    next = m.header.pub_seq + 1;
                    got += 1;
                    any = true;
                }
                // Connected and drained the first sample: hold (lossy) until the burst is over.
                while hold && got > 0 && !burst_over.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                if !any && flag.load(Ordering::Relaxed) {
                    return (got, lost);
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        });
        // The subscriber connects at its next receive (within one poll).
        std::thread::sleep(Duration::from_millis(50));
        set_delivery(d);
        for _ in 1..n {
            out.send(MeasurementSample::default()).unwrap();
        }
        sent.store(true, Ordering::Relaxed);
        // One more once the reader has drained: a loss before it shows as a gap.
        std::thread::sleep(Duration::from_millis(50));
        out.send(MeasurementSample::default()).unwrap();
        done.store(true, Ordering::Relaxed);
        let r = reader.join().unwrap();
        set_delivery(Delivery::Lossless);
        r
    }

    #[test]
    fn lossless_publishers_wait_for_a_slow_subscriber_and_lossy_ones_do_not() {
        let n = 3 * SUBSCRIBER_BUFFER as u64;
        assert_eq!(
            slow_subscriber("lossless", Delivery::Lossless, n),
            (n + 1, 0)
        );
        // A burst into a full queue loses samples, and the next received one reveals how many.
        let (got, lost) = slow_subscriber("lossy", Delivery::Lossy, n);
        assert!(got < n && lost > 0, "got {got}, lost {lost}");
        assert_eq!(got + lost, n + 1);
    }

    /// A SIGTERM that arrives right after `Bus::for_service` — before any loop looked at the
    /// signals — is caught, not fatal, and stays seen. Run in a child process of this test binary, since
    /// the signal goes to the whole process.
    #[test]
    fn a_sigterm_right_after_the_bus_is_up_is_caught_and_sticks() {
        const CHILD: &str = "FRSBA_WIRE_SIGTERM_CHILD";
        let name = "bus::tests::a_sigterm_right_after_the_bus_is_up_is_caught_and_sticks";
        if std::env::var_os(CHILD).is_some() {
            let domain = domain("sigterm");
            let bus = Bus::<ipc::Service>::for_service(domain.name(), "child").unwrap();
            let sent = std::process::Command::new("kill")
                .args(["-TERM", &std::process::id().to_string()])
                .status()
                .unwrap();
            assert!(sent.success());
            let deadline = std::time::Instant::now() + Duration::from_secs(5);
            while !bus.termination_requested() {
                assert!(std::time::Instant::now() < deadline, "SIGTERM not seen");
                std::thread::sleep(Duration::from_millis(1));
            }
            assert!(bus.termination_requested(), "the request must stick");
            return;
        }
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", name, "--nocapture", "--test-threads=1"])
            .env(CHILD, "1")
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && stdout.contains("1 passed"),
            "child: {} \n{stdout}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
