//! The WT931 inclinometer on a serial port.
