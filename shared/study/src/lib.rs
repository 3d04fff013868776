//! The in-process closed loop and the paper's whole study built from the cores.
