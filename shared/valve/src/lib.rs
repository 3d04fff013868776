//! Valve driver core: 60 Hz PWM generation (and, later, the driver's own safety limits).
