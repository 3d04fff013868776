//! The command-line values every binary shares (services, the ident job, the `frsba` tool):
//! one set of clap enums, converted to the cores' types here.

use frsba_stages::ControllerKind;

/// How time advances in a run over IPC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Clock {
    /// Simulated time: the plant simulator advances when the chain has completed the period.
    #[default]
    Lockstep,
    /// 200 Hz paced by CLOCK_MONOTONIC; a late command is a deadline miss.
    Realtime,
}

impl Clock {
    /// The word on the command line (and in process-compose.yaml).
    pub fn name(self) -> &'static str {
        match self {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        }
    }
}

/// A tracking controller, as the command line names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Controller {
    /// The adaptive robust controller (C3).
    #[default]
    Arc,
    /// Sliding-mode control (C2).
    Smc,
    /// PID, relay-tuned first (C1).
    Pid,
}

impl From<Controller> for ControllerKind {
    fn from(c: Controller) -> Self {
        match c {
            Controller::Arc => ControllerKind::Arc,
            Controller::Smc => ControllerKind::Smc,
            Controller::Pid => ControllerKind::Pid,
        }
    }
}

impl From<ControllerKind> for Controller {
    fn from(k: ControllerKind) -> Self {
        match k {
            ControllerKind::Arc => Controller::Arc,
            ControllerKind::Smc => Controller::Smc,
            ControllerKind::Pid => Controller::Pid,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum as _;

    #[test]
    fn every_controller_converts_both_ways_and_keeps_its_name() {
        for c in Controller::value_variants() {
            let kind = ControllerKind::from(*c);
            assert_eq!(Controller::from(kind), *c);
            let word = c.to_possible_value().unwrap();
            assert_eq!(word.get_name(), kind.name());
        }
    }

    #[test]
    fn every_clock_keeps_its_name() {
        for c in Clock::value_variants() {
            assert_eq!(c.to_possible_value().unwrap().get_name(), c.name());
        }
    }
}
