//! The simulated actuator and its valves and sensors: the default hardware.
