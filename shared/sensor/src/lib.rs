//! Sensor acquisition core: calibration of raw readings, angular-rate estimation, WT931 frame parsing.
