//! Signals: multi-sine design with crest-factor minimization, the reference trajectories T1-T4, the performance indexes.
