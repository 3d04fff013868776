//! Which controller a tracking run uses.

use serde::Serialize;

/// The three controllers of the comparison, in the paper's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    Pid,
    Smc,
    Arc,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 3] = [
        ControllerKind::Pid,
        ControllerKind::Smc,
        ControllerKind::Arc,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Pid => "pid",
            ControllerKind::Smc => "smc",
            ControllerKind::Arc => "arc",
        }
    }

    /// The paper's label: C1 PID, C2 SMC, C3 ARC.
    pub fn label(self) -> &'static str {
        match self {
            ControllerKind::Pid => "C1 PID",
            ControllerKind::Smc => "C2 SMC",
            ControllerKind::Arc => "C3 ARC",
        }
    }

    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(name))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_whatever_their_case() {
        for k in ControllerKind::ALL {
            assert_eq!(ControllerKind::parse(k.name()), Some(k));
            assert_eq!(ControllerKind::parse(&k.name().to_uppercase()), Some(k));
        }
        assert_eq!(ControllerKind::parse("lqr"), None);
    }
}
