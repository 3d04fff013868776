//! The pure core of the viewer: wire samples in, columns of rows out (entity path, sample time,
//! k, value), with no Rerun and no iceoryx2 in sight — so unit tests drive it sample by sample.
//!
//! Why columns: a lockstep run publishes ≈ 150 000 samples per second of wall time; logging them
//! row by row through Rerun would make the viewer the slowest consumer, and in lockstep the
//! chain waits for its slowest consumer. [`Mapper::push`] only appends numbers to per-entity
//! buffers; the shell hands the buffers to Rerun as one `send_columns` chunk per entity.
//!
//! Why one entity subtree per episode: every episode restarts its sample time at 0, so two
//! episodes in one subtree would draw on top of each other. The subtree is named after what the
//! episode runs ([`subtree_base`]); a second episode with the same name gets `_run2`, `_run3`, …
//!
//! Ordering: the viewer polls its inboxes one after the other, so a data sample may be read
//! before the episode sample that announces it (published earlier, read later). Such samples
//! wait in a small per-episode buffer until their episode arrives; if it never does (the viewer
//! started mid-run and no history was delivered) they are shown under `unknown/episode<id>`.
//!
//! The processes' warnings and errors (topic `frsba/log`, [`Mapper::push_log`]) become text log
//! rows ([`LogRow`]): a line of an episode the viewer shows goes to `<ep>/log/<process>` at the
//! place in the episode where it was logged, any other to `log/<process>`; every line also
//! carries its own wall-clock time.

use std::collections::{BTreeMap, HashMap, VecDeque};

use frsba_wire::{ControllerCode, EpisodeKind, EpisodeSample, FitSample, Header, LogSample};

use crate::entities::N_SLOTS;
pub use crate::entities::{Incoming, Signal, Topic};
pub use crate::layout::{Panel, Subtree, SubtreeKind, gamma_panels, panels};
use crate::loss::{LossCounter, Seen, TopicCount};

/// The columns of one entity gathered since the last drain.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Column {
    /// Entity path (no leading slash).
    pub path: String,
    /// `header.sample_time_ns` of each row (the `time` timeline).
    pub time_ns: Vec<i64>,
    /// `header.seq` of each row (the `k` timeline).
    pub seq: Vec<i64>,
    pub value: Vec<f64>,
}

/// Static styling of a series, sent once when the series first appears.
#[derive(Debug, Clone, PartialEq)]
pub struct Style {
    pub path: String,
    pub label: String,
    pub color: [u8; 3],
}

/// One warning or error for Rerun's text log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogRow {
    /// `<subtree>/log/<process>` for a line of an episode the viewer shows, else
    /// `log/<process>`.
    pub path: String,
    /// ROS 2 numbers (`frsba_wire::log_level`): 10 debug, 20 info, 30 warn, 40 error.
    pub level: u8,
    pub text: String,
    /// CLOCK_REALTIME when it was logged, ns since the epoch (the `wall_time` timeline).
    pub wall_ns: i64,
    /// Its place in its episode (the `time` and `k` timelines): the sample time and k of the
    /// episode's newest measurement published before it; None for a line of no episode.
    pub at: Option<(i64, i64)>,
}

/// What the shell must send to Rerun.
#[derive(Debug, Default)]
pub struct Batch {
    pub columns: Vec<Column>,
    /// Text log rows, in the order they were placed.
    pub logs: Vec<LogRow>,
    pub styles: Vec<Style>,
    /// Static markdown documents (entity path, text).
    pub texts: Vec<(String, String)>,
    /// Every subtree so far, when one was added since the last drain (rebuild the blueprint).
    pub layout: Option<Vec<Subtree>>,
}

impl Batch {
    pub fn rows(&self) -> usize {
        self.columns.iter().map(|c| c.value.len()).sum()
    }
}

/// Per-topic counts for the stats file and the summary.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct TopicStats {
    #[serde(flatten)]
    pub count: TopicCount,
    /// Received samples that belong to no episode (episode 0, or an idle one).
    pub ignored: u64,
}

/// Samples of an unannounced episode held back at most: the episode sample is at most one poll
/// behind its data (≈ 1 500 samples of a lockstep chain, 50 in real time); beyond that the
/// episode is taken for one the viewer will never see announced.
pub const PENDING_LIMIT: usize = 2048;

/// Unpaired samples the error join keeps per side: the viewer drains one inbox after the
/// other, so either side may run a poll's worth ahead.
const JOIN_QUEUE: usize = frsba_wire::bus::SUBSCRIBER_BUFFER * 2;

/// Pairs the measured angle and the reference of the same k into e = θ − θd. Both topics
/// arrive in k order, but which of the two samples of one k is read first depends on when the
/// poll reached each inbox; an unpaired sample waits for its partner, and a k one side lost
/// (real time) is dropped once the other side has moved past it.
#[derive(Debug, Default)]
struct ErrorJoin {
    angles: VecDeque<(u64, f64)>,
    references: VecDeque<(u64, f64)>,
}

impl ErrorJoin {
    fn pair(
        mine: &mut VecDeque<(u64, f64)>,
        theirs: &mut VecDeque<(u64, f64)>,
        k: u64,
        value: f64,
    ) -> Option<(f64, f64)> {
        while theirs.front().is_some_and(|(j, _)| *j < k) {
            theirs.pop_front();
        }
        if let Some(&(j, other)) = theirs.front()
            && j == k
        {
            theirs.pop_front();
            return Some((value, other));
        }
        if mine.len() >= JOIN_QUEUE {
            mine.pop_front();
        }
        mine.push_back((k, value));
        None
    }

    /// Measurement(k): the error of k if its command was already read.
    fn measurement(&mut self, k: u64, angle_deg: f64) -> Option<f64> {
        Self::pair(&mut self.angles, &mut self.references, k, angle_deg).map(|(a, r)| a - r)
    }

    /// Command(k): the error of k if its measurement was already read.
    fn command(&mut self, k: u64, reference_deg: f64) -> Option<f64> {
        Self::pair(&mut self.references, &mut self.angles, k, reference_deg).map(|(r, a)| a - r)
    }
}

#[derive(Debug)]
struct EpisodeState {
    subtree: usize,
    kind: SubtreeKind,
    n_samples: u64,
    gamma_bounds: Option<([f64; 5], [f64; 5])>,
    bounds_rows: u8,
    /// (time, seq) of the last command.
    last_command: Option<(i64, i64)>,
    /// The tracking error pairs Measurement(k) with Command(k), whichever is read first.
    error: ErrorJoin,
    lost: [u64; 7],
    /// Where the episode's log lines go.
    logs: LogPlace,
}

impl EpisodeState {
    fn new(subtree: usize, kind: SubtreeKind) -> Self {
        Self {
            subtree,
            kind,
            n_samples: u64::MAX,
            gamma_bounds: None,
            bounds_rows: 0,
            last_command: None,
            error: ErrorJoin::default(),
            lost: [0; 7],
            logs: LogPlace::default(),
        }
    }
}

/// Measurements an episode remembers to place its log lines (≈ 20 s of real time, 30 ms of a
/// lockstep chain: more than a line's way to the viewer).
const RECENT: usize = frsba_wire::bus::SUBSCRIBER_BUFFER;

/// Where an episode's log lines go: at the newest measurement published before the line
/// (`stamp_ns` of both, CLOCK_MONOTONIC). A line the viewer gets before any measurement published
/// after it waits ([`WaitingLog`]): for such a measurement, or one flush period
/// ([`Mapper::drain`]) after it came (by then the measurements published before it have been
/// read: the viewer drains every inbox on each poll, and the line was published after them); at
/// the end, at once.
#[derive(Debug, Default)]
struct LogPlace {
    /// (stamp_ns, sample time, k) of the last [`RECENT`] measurements, oldest first.
    recent: VecDeque<(u64, i64, i64)>,
    waiting: Vec<WaitingLog>,
    /// Drains without a measurement: from the second on, the episode is taken for over and its
    /// `recent` shrinks to the newest.
    quiet_drains: u8,
}

#[derive(Debug)]
struct WaitingLog {
    line: LogSample,
    /// Drains since it came.
    drains: u8,
}

/// Lines placed: (line, (sample time, k)).
type Placed = Vec<(LogSample, (i64, i64))>;

impl LogPlace {
    /// The place of a line logged at `stamp_ns`: the newest remembered measurement published
    /// before it; the oldest remembered one if none was (sample 0 if there is none).
    fn locate(&self, stamp_ns: u64) -> (i64, i64) {
        let i = self.recent.partition_point(|m| m.0 <= stamp_ns);
        let m = if i > 0 {
            self.recent.get(i - 1)
        } else {
            self.recent.front()
        };
        m.map_or((0, 0), |&(_, t, k)| (t, k))
    }

    /// A measurement of the episode; returns the lines it places.
    fn measurement(&mut self, stamp_ns: u64, time_ns: i64, k: i64) -> Placed {
        if self.recent.len() >= RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back((stamp_ns, time_ns, k));
        self.quiet_drains = 0;
        if self.waiting.is_empty() {
            return Vec::new();
        }
        let (now, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.waiting)
            .into_iter()
            .partition(|w| w.line.header.stamp_ns < stamp_ns);
        self.waiting = later;
        now.into_iter()
            .map(|w| (w.line, self.locate(w.line.header.stamp_ns)))
            .collect()
    }

    /// A line of the episode: its place if a measurement published after it was seen, else it
    /// waits (None).
    fn line(&mut self, line: &LogSample) -> Option<(i64, i64)> {
        let stamp = line.header.stamp_ns;
        if self.recent.back().is_some_and(|m| m.0 > stamp) {
            return Some(self.locate(stamp));
        }
        self.waiting.push(WaitingLog {
            line: *line,
            drains: 0,
        });
        None
    }

    /// At a drain: the lines that waited one already (every line when `all`), placed.
    fn drain(&mut self, all: bool) -> Placed {
        self.quiet_drains = self.quiet_drains.saturating_add(1);
        let (now, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.waiting)
            .into_iter()
            .partition(|w| all || w.drains >= 1);
        self.waiting = later;
        for w in &mut self.waiting {
            w.drains = w.drains.saturating_add(1);
        }
        let placed = now
            .into_iter()
            .map(|w| (w.line, self.locate(w.line.header.stamp_ns)))
            .collect();
        if self.quiet_drains >= 2 && self.waiting.is_empty() && self.recent.len() > 1 {
            let newest = self.recent.back().copied();
            self.recent = newest.into_iter().collect();
        }
        placed
    }
}

#[derive(Debug)]
enum EpisodeEntry {
    /// Idle (or empty) episodes: services hold a safe state, nothing is plotted.
    Idle,
    Active(Box<EpisodeState>),
}

#[derive(Debug)]
struct FitStream {
    subtree: usize,
    publisher: u128,
    episode: u64,
    last_seq: u64,
    lost: u64,
}

/// Wire samples → columns of rows.
#[derive(Debug, Default)]
pub struct Mapper {
    columns: Vec<Column>,
    /// Rows ever pushed per column (the stats file's per-entity count).
    rows_total: Vec<u64>,
    /// Per subtree: the column of each signal slot.
    slots: Vec<[Option<u32>; N_SLOTS]>,
    subtrees: Vec<Subtree>,
    /// Base name → subtrees of that base so far.
    names: HashMap<String, u32>,
    episodes: HashMap<u64, EpisodeEntry>,
    /// Samples of episodes not yet announced, with the loss their arrival revealed.
    pending: HashMap<u64, Vec<(Incoming, u64)>>,
    fits: BTreeMap<u8, FitStream>,
    loss: [LossCounter; 7],
    ignored: [u64; 7],
    /// Topic `frsba/log`: its count, the rows placed since the last drain, rows per path.
    log_loss: LossCounter,
    logs: Vec<LogRow>,
    log_rows: BTreeMap<String, u64>,
    texts: Vec<(String, String)>,
    new_styles: Vec<Style>,
    layout_changed: bool,
    buffered: usize,
}

/// Entity-path-safe form of a name: ASCII letters, digits, `_` and `-`.
fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() { "unnamed".into() } else { s }
}

fn controller_name(code: u8) -> String {
    match ControllerCode::try_from(code) {
        Ok(ControllerCode::Arc) => "ARC".into(),
        Ok(ControllerCode::Smc) => "SMC".into(),
        Ok(ControllerCode::Pid) => "PID".into(),
        Err(_) => format!("controller{code}"),
    }
}

/// The subtree an episode is shown in, before the repeat suffix, with its kind and title; `None`
/// for idle (or empty) episodes, which plot nothing.
pub fn subtree_base(e: &EpisodeSample) -> Option<(String, SubtreeKind, String)> {
    if e.header.episode == 0 || e.n_samples == 0 {
        return None;
    }
    let seed = e.seed;
    match e.episode_kind() {
        Ok(EpisodeKind::Tracking) => {
            let traj = sanitize(e.trajectory_name());
            let ctrl = controller_name(e.controller);
            Some((
                format!("tracking/{traj}_{ctrl}_seed{seed}"),
                SubtreeKind::Tracking,
                format!("{} {ctrl} seed {seed}", e.trajectory_name()),
            ))
        }
        Ok(EpisodeKind::Excitation) => Some((
            format!("excitation/data{}_seed{seed}", e.signal),
            SubtreeKind::Excitation,
            format!("Data {} seed {seed}", e.signal),
        )),
        Ok(EpisodeKind::Relay) => Some((
            format!("relay/seed{seed}"),
            SubtreeKind::Relay,
            format!("relay seed {seed}"),
        )),
        _ => None,
    }
}

fn info_markdown(e: &EpisodeSample, path: &str) -> String {
    let kind = match e.episode_kind() {
        Ok(EpisodeKind::Tracking) => "tracking",
        Ok(EpisodeKind::Excitation) => "excitation",
        Ok(EpisodeKind::Relay) => "relay",
        _ => "other",
    };
    let clock = if e.is_realtime() {
        "real time"
    } else {
        "lockstep"
    };
    let mut s = format!(
        "# `{path}`\n\n| field | value |\n|---|---|\n| episode id | {} |\n| kind | {kind} |\n\
         | seed | {} |\n| samples | {} |\n| clock | {clock} |\n",
        e.header.episode, e.seed, e.n_samples
    );
    if e.is(EpisodeKind::Tracking) {
        s += &format!(
            "| controller | {} |\n| trajectory | {} |\n| PID gains (kp, ki, kd) | {:?} |\n",
            controller_name(e.controller),
            e.trajectory_name(),
            e.pid_gains
        );
        for i in 0..5 {
            s += &format!(
                "| γ{} nominal [min, max] | {:.6e} [{:.6e}, {:.6e}] |\n",
                i + 1,
                e.model.gamma_nominal[i],
                e.model.gamma_min[i],
                e.model.gamma_max[i]
            );
        }
    }
    if e.is(EpisodeKind::Excitation) {
        s += &format!(
            "| signal | Data {} |\n| precharge samples | {} |\n",
            e.signal, e.precharge_samples
        );
    }
    s
}

impl Mapper {
    pub fn new() -> Self {
        Self::default()
    }

    /// Rows waiting for the next [`Mapper::drain`].
    pub fn buffered_rows(&self) -> usize {
        self.buffered
    }

    /// Every subtree so far.
    pub fn subtrees(&self) -> &[Subtree] {
        &self.subtrees
    }

    /// Per-topic counts, keyed by the topic's short name.
    pub fn topic_stats(&self) -> BTreeMap<&'static str, TopicStats> {
        let mut stats: BTreeMap<_, _> = Topic::ALL
            .iter()
            .map(|t| {
                (
                    t.short(),
                    TopicStats {
                        count: self.loss[t.index()].count(),
                        ignored: self.ignored[t.index()],
                    },
                )
            })
            .collect();
        stats.insert(
            crate::entities::LOG_SHORT,
            TopicStats {
                count: self.log_loss.count(),
                ignored: 0,
            },
        );
        stats
    }

    /// Rows pushed so far per entity path (text log rows once placed).
    pub fn entity_rows(&self) -> BTreeMap<String, u64> {
        let mut rows: BTreeMap<String, u64> = self
            .columns
            .iter()
            .zip(&self.rows_total)
            .map(|(c, n)| (c.path.clone(), *n))
            .collect();
        rows.extend(self.log_rows.iter().map(|(p, n)| (p.clone(), *n)));
        rows
    }

    /// Account for and map one sample from publisher port `publisher`.
    pub fn push(&mut self, publisher: u128, msg: Incoming) {
        let topic = msg.topic();
        let gap = match self.loss[topic.index()].observe(publisher, msg.header().pub_seq) {
            Seen::Gap { lost } => lost,
            _ => 0,
        };
        match msg {
            Incoming::Episode(e) => self.on_episode(&e),
            Incoming::Fit(f) => self.on_fit(publisher, &f, gap),
            data => self.on_data(data, gap),
        }
    }

    fn new_subtree(&mut self, base: String, kind: SubtreeKind, title: String) -> usize {
        let used = self.names.entry(base.clone()).or_insert(0);
        *used += 1;
        let (path, title) = if *used == 1 {
            (base, title)
        } else {
            (format!("{base}_run{used}"), format!("{title} (run {used})"))
        };
        self.subtrees.push(Subtree { path, kind, title });
        self.slots.push([None; N_SLOTS]);
        self.layout_changed = true;
        self.subtrees.len() - 1
    }

    fn on_episode(&mut self, e: &EpisodeSample) {
        let id = e.header.episode;
        if self.episodes.contains_key(&id) {
            return;
        }
        let entry = match subtree_base(e) {
            None => EpisodeEntry::Idle,
            Some((base, kind, title)) => {
                let subtree = self.new_subtree(base, kind, title);
                let path = self.subtrees[subtree].path.clone();
                self.texts
                    .push((format!("{path}/info"), info_markdown(e, &path)));
                EpisodeEntry::Active(Box::new(EpisodeState {
                    n_samples: e.n_samples,
                    gamma_bounds: (kind == SubtreeKind::Tracking)
                        .then_some((e.model.gamma_min, e.model.gamma_max)),
                    ..EpisodeState::new(subtree, kind)
                }))
            }
        };
        self.episodes.insert(id, entry);
        if let Some(waiting) = self.pending.remove(&id) {
            for (msg, gap) in waiting {
                self.on_data(msg, gap);
            }
        }
    }

    /// Give an episode that was never announced its own `unknown/` subtree and map what waited.
    fn adopt_unknown(&mut self, id: u64) {
        let subtree = self.new_subtree(
            format!("unknown/episode{id}"),
            SubtreeKind::Unknown,
            format!("episode {id}"),
        );
        self.episodes.insert(
            id,
            EpisodeEntry::Active(Box::new(EpisodeState::new(subtree, SubtreeKind::Unknown))),
        );
        if let Some(waiting) = self.pending.remove(&id) {
            for (msg, gap) in waiting {
                self.on_data(msg, gap);
            }
        }
    }

    fn row(&mut self, subtree: usize, signal: Signal, h: &Header, value: f64) {
        let slot = signal.slot();
        let col = match self.slots[subtree][slot] {
            Some(c) => c as usize,
            None => {
                let path = format!("{}/{}", self.subtrees[subtree].path, signal.rel_path());
                self.new_styles.push(Style {
                    path: path.clone(),
                    label: signal.label(),
                    color: signal.color(),
                });
                self.columns.push(Column {
                    path,
                    ..Column::default()
                });
                self.rows_total.push(0);
                let c = self.columns.len() - 1;
                self.slots[subtree][slot] = Some(c as u32);
                c
            }
        };
        let column = &mut self.columns[col];
        column
            .time_ns
            .push(i64::try_from(h.sample_time_ns).unwrap_or(i64::MAX));
        column.seq.push(i64::try_from(h.seq).unwrap_or(i64::MAX));
        column.value.push(value);
        self.rows_total[col] += 1;
        self.buffered += 1;
    }

    fn on_data(&mut self, msg: Incoming, gap: u64) {
        let topic = msg.topic();
        let id = msg.header().episode;
        let state = match self.episodes.get_mut(&id) {
            Some(EpisodeEntry::Active(s)) => s,
            Some(EpisodeEntry::Idle) => {
                self.ignored[topic.index()] += 1;
                return;
            }
            None if id == 0 => {
                self.ignored[topic.index()] += 1;
                return;
            }
            None => {
                let waiting = self.pending.entry(id).or_default();
                waiting.push((msg, gap));
                if waiting.len() > PENDING_LIMIT {
                    self.adopt_unknown(id);
                }
                return;
            }
        };
        let subtree = state.subtree;
        let kind = state.kind;
        let h = *msg.header();
        // Rows to add, gathered first so the episode state and the columns are borrowed apart.
        let mut rows: Vec<(Signal, f64)> = Vec::with_capacity(16);
        let mut placed = Placed::new();
        if gap > 0 {
            state.lost[topic.index()] += gap;
            rows.push((Signal::Lost(topic), state.lost[topic.index()] as f64));
        }
        let angle_reference = kind != SubtreeKind::Excitation;
        match msg {
            Incoming::Raw(_) | Incoming::Episode(_) | Incoming::Fit(_) => {}
            Incoming::Truth(t) => {
                rows.push((Signal::AngleTrue, t.angle_deg));
                rows.push((Signal::PressureTrue, t.pressure_kpa));
            }
            Incoming::Measurement(m) => {
                let here = (
                    i64::try_from(h.sample_time_ns).unwrap_or(i64::MAX),
                    i64::try_from(h.seq).unwrap_or(i64::MAX),
                );
                placed = state.logs.measurement(h.stamp_ns, here.0, here.1);
                rows.push((Signal::AngleMeasured, m.angle_deg));
                rows.push((Signal::PressureChamber, m.chamber_kpa));
                rows.push((Signal::PressureSupply, m.supply_kpa));
                if angle_reference && let Some(e) = state.error.measurement(h.seq, m.angle_deg) {
                    rows.push((Signal::Error, e));
                }
            }
            Incoming::Command(c) => {
                if angle_reference {
                    rows.push((Signal::AngleReference, c.reference[0]));
                    if let Some(e) = state.error.command(h.seq, c.reference[0]) {
                        rows.push((Signal::Error, e));
                    }
                }
                rows.push((Signal::PressureDesired, c.desired_pressure_kpa));
                rows.push((Signal::DutyU1, c.duty[0]));
                rows.push((Signal::DutyU2, c.duty[1]));
                rows.push((Signal::Mode, f64::from(c.mode)));
                if gamma_panels(kind) {
                    for (i, g) in c.gamma_hat.iter().enumerate() {
                        rows.push((Signal::GammaEstimate(i), *g));
                    }
                }
                // The bounds are constant: a row at the first and at the last command draws
                // them across the episode.
                let t = (h.sample_time_ns as i64, h.seq as i64);
                let first = state.last_command.is_none();
                let last = h.seq.saturating_add(1) == state.n_samples;
                state.last_command = Some(t);
                if let Some((lo, hi)) = state.gamma_bounds
                    && (first || (last && state.bounds_rows < 2))
                {
                    state.bounds_rows += 1;
                    for i in 0..5 {
                        rows.push((Signal::GammaMin(i), lo[i]));
                        rows.push((Signal::GammaMax(i), hi[i]));
                    }
                }
            }
            Incoming::Coils(c) => {
                rows.push((Signal::DutyU1Applied, c.applied_duty[0]));
                rows.push((Signal::DutyU2Applied, c.applied_duty[1]));
                rows.push((Signal::SafetyState, f64::from(c.safety_state)));
            }
        }
        for (signal, value) in rows {
            self.row(subtree, signal, &h, value);
        }
        for (line, at) in placed {
            self.place_log(Some(subtree), &line, Some(at));
        }
    }

    /// Account for one log line from publisher port `publisher`: a line of an episode the
    /// viewer shows waits for its place in it ([`WaitingLog`]), any other is placed at once
    /// under `log/<process>`.
    pub fn push_log(&mut self, publisher: u128, line: &LogSample) {
        self.log_loss.observe(publisher, line.header.pub_seq);
        // Counted from here until a drain takes its row.
        self.buffered += 1;
        let id = line.header.episode;
        if id != 0
            && let Some(EpisodeEntry::Active(state)) = self.episodes.get_mut(&id)
        {
            let subtree = state.subtree;
            if let Some(at) = state.logs.line(line) {
                self.place_log(Some(subtree), line, Some(at));
            }
            return;
        }
        self.place_log(None, line, None);
    }

    /// A text log row of `line`, in `subtree` at `at`, or under `log/` when `subtree` is None.
    fn place_log(&mut self, subtree: Option<usize>, line: &LogSample, at: Option<(i64, i64)>) {
        let process = sanitize(line.name());
        let path = match subtree {
            Some(s) => format!(
                "{}/{}/{process}",
                self.subtrees[s].path,
                crate::entities::LOG_ROOT
            ),
            None => format!("{}/{process}", crate::entities::LOG_ROOT),
        };
        *self.log_rows.entry(path.clone()).or_insert(0) += 1;
        self.logs.push(LogRow {
            path,
            level: line.level,
            text: line.msg().to_string(),
            wall_ns: i64::try_from(line.wall_ns).unwrap_or(i64::MAX),
            at,
        });
    }

    /// Place the waiting log lines that have waited a drain (all of them when `all`).
    fn place_waiting_logs(&mut self, all: bool) {
        let mut placed = Vec::new();
        for entry in self.episodes.values_mut() {
            let EpisodeEntry::Active(state) = entry else {
                continue;
            };
            let subtree = state.subtree;
            placed.extend(
                state
                    .logs
                    .drain(all)
                    .into_iter()
                    .map(|(line, at)| (subtree, line, at)),
            );
        }
        // In the order they were logged, whatever the order of the episodes.
        placed.sort_by_key(|(_, line, _)| line.header.stamp_ns);
        for (subtree, line, at) in placed {
            self.place_log(Some(subtree), &line, Some(at));
        }
    }

    fn on_fit(&mut self, publisher: u128, f: &FitSample, gap: u64) {
        let h = f.header;
        let record = f.record;
        let continues = self.fits.get(&record).is_some_and(|s| {
            s.publisher == publisher && s.episode == h.episode && h.seq > s.last_seq
        });
        if !continues {
            let subtree = self.new_subtree(
                format!("ident/data{record}"),
                SubtreeKind::Fit,
                format!("fit Data {record}"),
            );
            self.fits.insert(
                record,
                FitStream {
                    subtree,
                    publisher,
                    episode: h.episode,
                    last_seq: h.seq,
                    lost: 0,
                },
            );
        }
        let Some(stream) = self.fits.get_mut(&record) else {
            return;
        };
        stream.last_seq = h.seq;
        stream.lost += gap;
        let (subtree, lost) = (stream.subtree, stream.lost);
        if gap > 0 {
            self.row(subtree, Signal::Lost(Topic::Fit), &h, lost as f64);
        }
        self.row(subtree, Signal::FitAngleMeasured, &h, f.angle_deg);
        self.row(subtree, Signal::FitAngleModel, &h, f.model_angle_deg);
        self.row(subtree, Signal::FitPressure, &h, f.pressure_kpa);
        self.row(subtree, Signal::FitPct, &h, f.fit_pct);
    }

    /// Everything gathered since the last drain (with the log lines that have waited a drain
    /// for their place).
    pub fn drain(&mut self) -> Batch {
        self.place_waiting_logs(false);
        self.take_batch()
    }

    fn take_batch(&mut self) -> Batch {
        // Lines still waiting for their place stay counted.
        let waiting: usize = self
            .episodes
            .values()
            .map(|e| match e {
                EpisodeEntry::Active(s) => s.logs.waiting.len(),
                EpisodeEntry::Idle => 0,
            })
            .sum();
        let columns = self
            .columns
            .iter_mut()
            .filter(|c| !c.value.is_empty())
            .map(|c| Column {
                path: c.path.clone(),
                time_ns: std::mem::take(&mut c.time_ns),
                seq: std::mem::take(&mut c.seq),
                value: std::mem::take(&mut c.value),
            })
            .collect();
        self.buffered = waiting;
        let layout = std::mem::take(&mut self.layout_changed).then(|| self.subtrees.clone());
        Batch {
            columns,
            logs: std::mem::take(&mut self.logs),
            styles: std::mem::take(&mut self.new_styles),
            texts: std::mem::take(&mut self.texts),
            layout,
        }
    }

    /// End of the recording: episodes never announced get their `unknown/` subtree, bounds get
    /// their closing row where the last command never came; then the last [`Mapper::drain`].
    pub fn finish(&mut self) -> Batch {
        let mut ids: Vec<u64> = self.pending.keys().copied().collect();
        ids.sort_unstable();
        for id in ids {
            self.adopt_unknown(id);
        }
        let mut closing = Vec::new();
        for state in self.episodes.values() {
            if let EpisodeEntry::Active(s) = state
                && let (Some((lo, hi)), Some((t, k))) = (s.gamma_bounds, s.last_command)
                && s.bounds_rows < 2
                && k > 0
            {
                let h = Header {
                    seq: k as u64,
                    sample_time_ns: t as u64,
                    ..Header::default()
                };
                closing.push((s.subtree, h, lo, hi));
            }
        }
        closing.sort_by_key(|c| c.0);
        for (subtree, h, lo, hi) in closing {
            for i in 0..5 {
                self.row(subtree, Signal::GammaMin(i), &h, lo[i]);
                self.row(subtree, Signal::GammaMax(i), &h, hi[i]);
            }
        }
        for s in self.episodes.values_mut() {
            if let EpisodeEntry::Active(s) = s {
                s.bounds_rows = 2;
            }
        }
        self.place_waiting_logs(true);
        self.take_batch()
    }

    /// A markdown table of what was received and lost (logged at `viewer/summary`).
    pub fn summary_markdown(&self) -> String {
        let mut s = String::from(
            "# viewer: received and lost per topic\n\n\
             | topic | received | lost | before first | publishers | ignored |\n\
             |---|---|---|---|---|---|\n",
        );
        for (name, t) in self.topic_stats() {
            s += &format!(
                "| {name} | {} | {} | {} | {} | {} |\n",
                t.count.received, t.count.lost, t.count.before_first, t.count.publishers, t.ignored
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_wire::ModelWire;
    use frsba_wire::{CoilSample, CommandSample, MeasurementSample, RawSample, TruthSample};

    const TS_NS: u64 = 5_000_000;

    fn header(k: u64, episode: u64, pub_seq: u64) -> Header {
        Header {
            seq: k,
            sample_time_ns: k * TS_NS,
            episode,
            pub_seq,
            ..Header::default()
        }
    }

    fn tracking(id: u64, n: u64, seed: u64) -> EpisodeSample {
        let mut e = EpisodeSample {
            header: header(0, id, 0),
            seed,
            n_samples: n,
            kind: EpisodeKind::Tracking.into(),
            controller: ControllerCode::Arc.into(),
            model: ModelWire {
                gamma_min: [1.0, 2.0, 3.0, 4.0, 5.0],
                gamma_max: [10.0, 20.0, 30.0, 40.0, 50.0],
                ..ModelWire::default()
            },
            ..EpisodeSample::default()
        };
        e.set_trajectory_name("T1");
        e
    }

    fn measurement(k: u64, ep: u64, angle: f64) -> Incoming {
        Incoming::Measurement(MeasurementSample {
            header: header(k, ep, k),
            angle_deg: angle,
            chamber_kpa: 100.0 + k as f64,
            supply_kpa: 400.0,
            ..MeasurementSample::default()
        })
    }

    fn command(k: u64, ep: u64, reference: f64) -> Incoming {
        Incoming::Command(CommandSample {
            header: header(k, ep, k),
            reference: [reference, 0.0, 0.0, 0.0],
            duty: [0.25, 0.5],
            desired_pressure_kpa: 150.0,
            gamma_hat: [1.5, 2.5, 3.5, 4.5, 5.5],
            mode: 1,
            ..CommandSample::default()
        })
    }

    fn column<'a>(b: &'a Batch, path: &str) -> &'a Column {
        b.columns
            .iter()
            .find(|c| c.path == path)
            .unwrap_or_else(|| panic!("no column {path}"))
    }

    /// Run `n` complete control periods of episode `ep` through the mapper.
    fn run_periods(m: &mut Mapper, ep: u64, n: u64, pub_base: u64) {
        for k in 0..n {
            let p = pub_base + k;
            m.push(
                2,
                Incoming::Raw(RawSample {
                    header: header(k, ep, p),
                    ..RawSample::default()
                }),
            );
            m.push(
                1,
                Incoming::Truth(TruthSample {
                    header: header(k, ep, p),
                    angle_deg: 10.0,
                    pressure_kpa: 120.0,
                    ..TruthSample::default()
                }),
            );
            let mut ms = measurement(k, ep, 10.0 + k as f64);
            if let Incoming::Measurement(s) = &mut ms {
                s.header.pub_seq = p;
            }
            m.push(3, ms);
            let mut c = command(k, ep, 9.0);
            if let Incoming::Command(s) = &mut c {
                s.header.pub_seq = p;
            }
            m.push(4, c);
            m.push(
                5,
                Incoming::Coils(CoilSample {
                    header: header(k, ep, p),
                    applied_duty: [0.2, 0.4],
                    safety_state: 0,
                    ..CoilSample::default()
                }),
            );
        }
    }

    #[test]
    fn a_tracking_episode_has_one_row_per_sample_in_its_own_subtree() {
        let mut m = Mapper::new();
        m.push(9, Incoming::Episode(tracking(7, 4, 3)));
        run_periods(&mut m, 7, 4, 0);
        let b = m.drain();
        let base = "tracking/T1_ARC_seed3";
        for rel in [
            "angle/measured",
            "angle/reference",
            "angle/true",
            "error",
            "pressure/chamber",
            "pressure/desired",
            "pressure/supply",
            "pressure/true",
            "duty/u1",
            "duty/u2",
            "duty/u1_applied",
            "duty/u2_applied",
            "mode",
            "valve/safety_state",
            "gamma/g1/estimate",
            "gamma/g5/estimate",
        ] {
            let c = column(&b, &format!("{base}/{rel}"));
            assert_eq!(c.value.len(), 4, "{rel}");
            assert_eq!(
                c.time_ns,
                vec![0, 5_000_000, 10_000_000, 15_000_000],
                "{rel}"
            );
            assert_eq!(c.seq, vec![0, 1, 2, 3], "{rel}");
        }
        // Error = measured angle of the same k − θd.
        assert_eq!(
            column(&b, &format!("{base}/error")).value,
            vec![1.0, 2.0, 3.0, 4.0]
        );
        assert_eq!(
            column(&b, &format!("{base}/pressure/chamber")).value,
            vec![100.0, 101.0, 102.0, 103.0]
        );
        // Bounds: one row at the first and one at the last command.
        let g2min = column(&b, &format!("{base}/gamma/g2/min"));
        assert_eq!(g2min.value, vec![2.0, 2.0]);
        assert_eq!(g2min.time_ns, vec![0, 15_000_000]);
        assert_eq!(
            column(&b, &format!("{base}/gamma/g5/max")).value,
            vec![50.0, 50.0]
        );
        // Nothing lost, so no loss series.
        assert!(b.columns.iter().all(|c| !c.path.contains("/lost/")));
        assert_eq!(b.layout.as_ref().map(Vec::len), Some(1));
        assert!(
            b.texts
                .iter()
                .any(|(p, t)| p == &format!("{base}/info") && t.contains("ARC"))
        );
        // Styles once per series, rows counted.
        assert_eq!(b.styles.len(), b.columns.len());
        assert_eq!(m.entity_rows()[&format!("{base}/mode")], 4);
        let stats = m.topic_stats();
        assert_eq!(stats["command"].count.received, 4);
        assert_eq!(stats["episode"].count.received, 1);
        // The next drain is empty and the styles are not sent again.
        let again = m.drain();
        assert_eq!(again.rows(), 0);
        assert!(again.styles.is_empty() && again.layout.is_none());
    }

    #[test]
    fn repeats_get_their_own_subtree_and_idle_data_is_ignored() {
        let mut m = Mapper::new();
        m.push(9, Incoming::Episode(tracking(1, 2, 3)));
        run_periods(&mut m, 1, 2, 0);
        let idle = EpisodeSample {
            header: header(0, 2, 1),
            kind: EpisodeKind::Idle.into(),
            ..EpisodeSample::default()
        };
        m.push(9, Incoming::Episode(idle));
        m.push(3, measurement(0, 2, 0.0));
        m.push(
            9,
            Incoming::Episode(EpisodeSample {
                header: header(0, 3, 2),
                ..tracking(3, 2, 3)
            }),
        );
        run_periods(&mut m, 3, 2, 2);
        let b = m.drain();
        let paths: Vec<&str> = m.subtrees().iter().map(|s| s.path.as_str()).collect();
        assert_eq!(
            paths,
            ["tracking/T1_ARC_seed3", "tracking/T1_ARC_seed3_run2"]
        );
        assert_eq!(
            column(&b, "tracking/T1_ARC_seed3_run2/angle/measured")
                .value
                .len(),
            2
        );
        assert_eq!(
            column(&b, "tracking/T1_ARC_seed3/angle/measured")
                .value
                .len(),
            2
        );
        assert_eq!(m.topic_stats()["measurement"].ignored, 1);
    }

    #[test]
    fn samples_read_before_their_episode_wait_for_it() {
        let mut m = Mapper::new();
        m.push(3, measurement(0, 5, 1.0));
        m.push(4, command(0, 5, 0.5));
        assert_eq!(m.buffered_rows(), 0);
        m.push(9, Incoming::Episode(tracking(5, 10, 1)));
        let b = m.drain();
        assert_eq!(
            column(&b, "tracking/T1_ARC_seed1/angle/measured").value,
            vec![1.0]
        );
        assert_eq!(column(&b, "tracking/T1_ARC_seed1/error").value, vec![0.5]);
    }

    #[test]
    fn the_error_pairs_measurement_and_command_of_the_same_k_in_either_order() {
        let mut j = ErrorJoin::default();
        // Measurement first.
        assert_eq!(j.measurement(0, 5.0), None);
        assert_eq!(j.command(0, 1.0), Some(4.0));
        // Command first (the poll reached the command inbox after both were published).
        assert_eq!(j.command(1, 2.0), None);
        assert_eq!(j.measurement(1, 7.0), Some(5.0));
        // k = 2 lost on the command side: its measurement is dropped once k = 3 pairs.
        assert_eq!(j.measurement(2, 1.0), None);
        assert_eq!(j.measurement(3, 9.0), None);
        assert_eq!(j.command(3, 4.0), Some(5.0));
        assert!(j.angles.is_empty() && j.references.is_empty());
        // In a mapper: commands read ahead of their measurements still give every error row.
        let mut m = Mapper::new();
        m.push(9, Incoming::Episode(tracking(1, 3, 0)));
        for k in 0..3 {
            m.push(4, command(k, 1, 1.0));
        }
        for k in 0..3 {
            m.push(3, measurement(k, 1, 2.0 + k as f64));
        }
        let b = m.drain();
        let e = column(&b, "tracking/T1_ARC_seed0/error");
        assert_eq!(e.value, vec![1.0, 2.0, 3.0]);
        assert_eq!(e.seq, vec![0, 1, 2]);
    }

    #[test]
    fn an_episode_never_announced_ends_up_under_unknown() {
        let mut m = Mapper::new();
        for k in 0..3 {
            m.push(3, measurement(k, 77, 1.0));
        }
        let b = m.finish();
        assert_eq!(
            column(&b, "unknown/episode77/angle/measured").value.len(),
            3
        );
        // And one flooding the pending buffer is adopted before the end.
        let mut m = Mapper::new();
        for k in 0..=PENDING_LIMIT as u64 {
            m.push(3, measurement(k, 78, 1.0));
        }
        assert_eq!(m.subtrees()[0].path, "unknown/episode78");
        assert_eq!(m.buffered_rows(), 3 * (PENDING_LIMIT + 1));
    }

    #[test]
    fn losses_are_counted_and_logged_where_they_happened() {
        let mut m = Mapper::new();
        m.push(9, Incoming::Episode(tracking(1, 100, 0)));
        m.push(3, measurement(0, 1, 1.0));
        // pub_seq 1 and 2 are missing.
        let mut ms = measurement(3, 1, 1.0);
        if let Incoming::Measurement(s) = &mut ms {
            s.header.pub_seq = 3;
        }
        m.push(3, ms);
        if let Incoming::Measurement(s) = &mut ms {
            s.header.seq = 9;
            s.header.sample_time_ns = 9 * TS_NS;
            s.header.pub_seq = 9;
        }
        m.push(3, ms);
        let b = m.drain();
        let lost = column(&b, "tracking/T1_ARC_seed0/lost/measurement");
        assert_eq!(lost.value, vec![2.0, 7.0]);
        assert_eq!(lost.time_ns, vec![3 * TS_NS as i64, 9 * TS_NS as i64]);
        let stats = m.topic_stats();
        assert_eq!(stats["measurement"].count.lost, 7);
        assert_eq!(stats["measurement"].count.received, 3);
        assert!(m.summary_markdown().contains("| measurement | 3 | 7 |"));
    }

    #[test]
    fn excitation_has_no_angle_reference_and_no_gamma() {
        let mut m = Mapper::new();
        let e = EpisodeSample {
            header: header(0, 4, 0),
            seed: 2,
            n_samples: 2,
            kind: EpisodeKind::Excitation.into(),
            signal: 2,
            ..EpisodeSample::default()
        };
        m.push(9, Incoming::Episode(e));
        run_periods(&mut m, 4, 2, 0);
        let b = m.drain();
        let base = "excitation/data2_seed2";
        assert_eq!(
            column(&b, &format!("{base}/pressure/desired")).value.len(),
            2
        );
        assert!(
            b.columns
                .iter()
                .all(|c| !c.path.ends_with("angle/reference")
                    && !c.path.ends_with("/error")
                    && !c.path.contains("gamma"))
        );
    }

    #[test]
    fn gamma_bounds_are_closed_at_the_end_of_a_cut_episode() {
        let mut m = Mapper::new();
        m.push(9, Incoming::Episode(tracking(1, 1000, 0)));
        run_periods(&mut m, 1, 3, 0);
        let b = m.finish();
        let c = column(&b, "tracking/T1_ARC_seed0/gamma/g1/min");
        assert_eq!(c.time_ns, vec![0, 2 * TS_NS as i64]);
        // finish() twice adds nothing.
        assert_eq!(m.finish().rows(), 0);
    }

    #[test]
    fn fit_records_get_subtrees_and_a_new_identification_a_new_one() {
        let mut m = Mapper::new();
        let fit = |k: u64, record: u8, pub_seq: u64| {
            Incoming::Fit(FitSample {
                header: header(k, 0, pub_seq),
                time_s: k as f64 * 0.005,
                pressure_kpa: 130.0,
                angle_deg: 20.0,
                model_angle_deg: 19.5,
                fit_pct: 91.0,
                record,
                ..FitSample::default()
            })
        };
        for k in 0..3 {
            m.push(5, fit(k, 1, k));
        }
        for k in 0..2 {
            m.push(5, fit(k, 2, 3 + k));
        }
        // A second identification: record 1 starts again at k = 0.
        m.push(5, fit(0, 1, 5));
        let b = m.drain();
        assert_eq!(column(&b, "ident/data1/angle/measured").value.len(), 3);
        assert_eq!(column(&b, "ident/data1/angle/model").value, vec![19.5; 3]);
        assert_eq!(column(&b, "ident/data1/pressure/input").value.len(), 3);
        assert_eq!(column(&b, "ident/data1/fit_pct").value, vec![91.0; 3]);
        assert_eq!(column(&b, "ident/data2/fit_pct").value.len(), 2);
        assert_eq!(column(&b, "ident/data1_run2/fit_pct").value.len(), 1);
        assert_eq!(m.topic_stats()["fit"].count.lost, 0);
    }

    #[test]
    fn every_signal_of_a_kind_is_in_one_of_its_panels() {
        let covered = |kind: SubtreeKind, rel: &str| {
            panels(kind).iter().any(|p| {
                p.queries.iter().any(|q| match q.strip_suffix("/**") {
                    Some(prefix) => rel.starts_with(&format!("{prefix}/")),
                    None => *q == rel,
                })
            }) || (gamma_panels(kind) && rel.starts_with("gamma/"))
        };
        let tracking = [
            Signal::AngleMeasured,
            Signal::AngleReference,
            Signal::AngleTrue,
            Signal::Error,
            Signal::PressureChamber,
            Signal::PressureDesired,
            Signal::PressureSupply,
            Signal::PressureTrue,
            Signal::DutyU1,
            Signal::DutyU2,
            Signal::DutyU1Applied,
            Signal::DutyU2Applied,
            Signal::Mode,
            Signal::SafetyState,
            Signal::GammaEstimate(0),
            Signal::GammaMin(4),
            Signal::Lost(Topic::Coils),
        ];
        for s in tracking {
            assert!(covered(SubtreeKind::Tracking, &s.rel_path()), "{s:?}");
        }
        for s in [
            Signal::FitAngleMeasured,
            Signal::FitAngleModel,
            Signal::FitPressure,
            Signal::FitPct,
            Signal::Lost(Topic::Fit),
        ] {
            assert!(covered(SubtreeKind::Fit, &s.rel_path()), "{s:?}");
        }
        // Slots are distinct.
        let mut slots: Vec<usize> = tracking.iter().map(|s| s.slot()).collect();
        slots.sort_unstable();
        slots.dedup();
        assert_eq!(slots.len(), tracking.len());
        assert!(Signal::FitPct.slot() < N_SLOTS);
    }

    fn log_line(episode: u64, stamp_ns: u64, pub_seq: u64, level: u8, text: &str) -> LogSample {
        let mut l = LogSample {
            header: Header {
                episode,
                stamp_ns,
                pub_seq,
                ..Header::default()
            },
            wall_ns: 1_760_000_000_000_000_000 + stamp_ns,
            level,
            ..LogSample::default()
        };
        l.set_name("controller");
        l.set_msg(text);
        l
    }

    /// Measurement k of episode `ep` published at `stamp_ns`.
    fn measured(k: u64, ep: u64, stamp_ns: u64) -> Incoming {
        let mut m = measurement(k, ep, 1.0);
        if let Incoming::Measurement(s) = &mut m {
            s.header.stamp_ns = stamp_ns;
        }
        m
    }

    /// (path, text, place) of each log row.
    type Rows<'a> = Vec<(&'a str, &'a str, Option<(i64, i64)>)>;

    fn placed(b: &Batch) -> Rows<'_> {
        b.logs
            .iter()
            .map(|l| (l.path.as_str(), l.text.as_str(), l.at))
            .collect()
    }

    #[test]
    fn a_log_line_goes_to_its_episode_at_the_measurement_published_before_it() {
        use frsba_wire::log_level::{ERROR, WARN};
        let mut m = Mapper::new();
        // Of no episode: under log/, at once, on its wall time only.
        m.push_log(7, &log_line(0, 5, 0, WARN, "supply below 300 kPa"));
        assert_eq!(m.buffered_rows(), 1);
        m.push(9, Incoming::Episode(tracking(1, 100, 0)));
        for k in 0..3 {
            m.push(3, measured(k, 1, 1000 + 10 * k));
        }
        // Logged between k = 1 and k = 2, read after both: at k = 1 at once.
        m.push_log(7, &log_line(1, 1015, 1, WARN, "late"));
        // Logged after k = 2 and read before anything later: it waits…
        m.push_log(7, &log_line(1, 1025, 2, ERROR, "waits"));
        // …for k = 3, published after it: at k = 2.
        m.push(3, measured(3, 1, 1030));
        // Another one waits for a measurement that never comes…
        m.push_log(7, &log_line(1, 1035, 3, WARN, "last"));
        let b = m.drain();
        let ep = "tracking/T1_ARC_seed0/log/controller";
        assert_eq!(
            placed(&b),
            [
                ("log/controller", "supply below 300 kPa", None),
                (ep, "late", Some((5_000_000, 1))),
                (ep, "waits", Some((10_000_000, 2))),
            ]
        );
        assert_eq!(b.logs[0].level, WARN);
        assert_eq!(b.logs[2].level, ERROR);
        assert_eq!(b.logs[0].wall_ns, 1_760_000_000_000_000_005);
        // …and is placed one drain later, at the newest measurement.
        assert_eq!(m.buffered_rows(), 1);
        let b = m.drain();
        assert_eq!(placed(&b), [(ep, "last", Some((15_000_000, 3)))]);
        assert_eq!(m.buffered_rows(), 0);
        assert_eq!(m.entity_rows()[ep], 3);
        assert_eq!(m.entity_rows()["log/controller"], 1);
        let stats = m.topic_stats();
        assert_eq!(stats["log"].count.received, 4);
        assert_eq!(stats["log"].count.lost, 0);
        assert!(m.summary_markdown().contains("| log | 4 | 0 |"));
    }

    #[test]
    fn log_lines_still_waiting_are_placed_at_the_end_and_lost_ones_counted() {
        let mut m = Mapper::new();
        m.push(9, Incoming::Episode(tracking(1, 100, 0)));
        // A line before any measurement of its episode, then a gap of two lines.
        m.push_log(7, &log_line(1, 10, 0, 30, "early"));
        m.push_log(7, &log_line(1, 20, 3, 40, "after a gap"));
        m.push(3, measured(0, 1, 500));
        // An episode never announced: its lines go under log/ at once.
        m.push_log(8, &log_line(42, 30, 0, 30, "unknown episode"));
        let b = m.finish();
        let ep = "tracking/T1_ARC_seed0/log/controller";
        assert_eq!(
            placed(&b),
            [
                (ep, "early", Some((0, 0))),
                (ep, "after a gap", Some((0, 0))),
                ("log/controller", "unknown episode", None),
            ]
        );
        assert_eq!(m.topic_stats()["log"].count.lost, 2);
        assert_eq!(m.finish().logs.len(), 0);
    }

    #[test]
    fn an_episode_over_keeps_only_its_newest_measurement_for_late_lines() {
        let mut p = LogPlace::default();
        for k in 0..10 {
            assert!(p.measurement(100 + k, k as i64 * 5, k as i64).is_empty());
        }
        assert_eq!(p.locate(104), (20, 4));
        assert_eq!(p.locate(5), (0, 0));
        assert!(p.drain(false).is_empty());
        assert_eq!(p.recent.len(), 10);
        assert!(p.drain(false).is_empty());
        assert_eq!(p.recent.len(), 1);
        // A late line: at the episode's end, at once.
        assert_eq!(p.line(&log_line(1, 104, 0, 30, "late")), Some((45, 9)));
        // One logged after the last measurement waits, and the end places it there.
        assert_eq!(p.line(&log_line(1, 200, 1, 30, "after")), None);
        let placed = p.drain(true);
        assert_eq!(placed.len(), 1);
        assert_eq!(placed[0].1, (45, 9));
    }

    #[test]
    fn names_are_entity_path_safe() {
        assert_eq!(sanitize("T1"), "T1");
        assert_eq!(sanitize("a b/c"), "a_b_c");
        assert_eq!(sanitize(""), "unnamed");
        let mut e = tracking(1, 1, 0);
        e.set_trajectory_name("sine 0.5Hz");
        let (path, _, _) = subtree_base(&e).unwrap();
        assert_eq!(path, "tracking/sine_0_5Hz_ARC_seed0");
        e.set_kind(EpisodeKind::Idle);
        assert!(subtree_base(&e).is_none());
    }
}
