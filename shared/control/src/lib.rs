//! Controllers: ARC, SMC and PID, working-mode selection, the inner pressure loop, relay auto-tuning.
