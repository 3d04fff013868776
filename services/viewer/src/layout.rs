//! How a subtree is laid out: its kind and the panels of its tab (the blueprint is built from
//! these in `sink`).

/// What a subtree shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SubtreeKind {
    Tracking,
    Excitation,
    Relay,
    /// Data of an episode the viewer never saw announced.
    Unknown,
    /// One identification record (topic FIT).
    Fit,
}

/// One entity subtree: an episode, or an identification record.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Subtree {
    /// Entity path of the subtree (no leading slash), e.g. `tracking/T1_ARC_seed3`.
    pub path: String,
    pub kind: SubtreeKind,
    /// Short human title (the blueprint's tab name).
    pub title: String,
}

/// What a view shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Time series.
    Plot,
    /// A markdown document.
    Document,
    /// Text log lines (the processes' warnings and errors).
    Log,
}

/// One view of a subtree's tab: a title and the entity queries (relative to the subtree).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Panel {
    pub title: &'static str,
    pub queries: &'static [&'static str],
    pub view: View,
}

const fn plot(title: &'static str, queries: &'static [&'static str]) -> Panel {
    Panel {
        title,
        queries,
        view: View::Plot,
    }
}

const INFO: Panel = Panel {
    title: "episode",
    queries: &["info"],
    view: View::Document,
};

/// The episode's warnings and errors (`<ep>/log/<process>`, [`crate::entities::LOG_ROOT`]).
const LOG: Panel = Panel {
    title: "warnings and errors",
    queries: &["log/**"],
    view: View::Log,
};

/// The tab of every process's warnings and errors (all text logs of the recording, whatever
/// their subtree; the queries are absolute).
pub const LOG_TAB: Panel = Panel {
    title: "log: warnings and errors",
    queries: &["/**"],
    view: View::Log,
};

/// The views of a subtree of `kind`, in layout order. γ̂ views come from [`gamma_panels`].
pub fn panels(kind: SubtreeKind) -> &'static [Panel] {
    const TRACKING: &[Panel] = &[
        plot("angle θ and reference θd (deg)", &["angle/**"]),
        plot("tracking error e (deg)", &["error"]),
        plot("pressures (kPa)", &["pressure/**"]),
        plot("duties u1, u2", &["duty/**"]),
        plot("working mode", &["mode"]),
        plot("valve safety, losses", &["valve/**", "lost/**"]),
        LOG,
        INFO,
    ];
    const EXCITATION: &[Panel] = &[
        plot("angle θ (deg)", &["angle/**"]),
        plot("pressures (kPa)", &["pressure/**"]),
        plot("duties u1, u2", &["duty/**"]),
        plot("working mode", &["mode"]),
        plot("valve safety, losses", &["valve/**", "lost/**"]),
        LOG,
        INFO,
    ];
    const FIT: &[Panel] = &[
        plot("angle: measured and model (deg)", &["angle/**"]),
        plot("input pressure (kPa)", &["pressure/**"]),
        plot("fit (%), losses", &["fit_pct", "lost/**"]),
    ];
    match kind {
        SubtreeKind::Tracking | SubtreeKind::Relay | SubtreeKind::Unknown => TRACKING,
        SubtreeKind::Excitation => EXCITATION,
        SubtreeKind::Fit => FIT,
    }
}

/// Whether a subtree of `kind` gets the γ̂ views (one per parameter: estimate, min, max).
pub fn gamma_panels(kind: SubtreeKind) -> bool {
    matches!(kind, SubtreeKind::Tracking | SubtreeKind::Unknown)
}
