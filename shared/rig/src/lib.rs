//! The rig file (`config/rigs/*.toml`, `frsba up --rig FILE`): which device backs each of the
//! rig's three signals — the bending angle, the two valves, the two pressures — and its
//! settings. The simulated rig (the default) is plant-sim behind the bus; a hardware rig names
//! a serial port or a sysfs path per device; a hardware-in-the-loop rig is a hardware rig whose
//! devices plant-sim emulates on pseudo-terminals (`[emulator]`).
//!
//! The file says only what a lab knows of its wiring. What the sensors are (resolution, ADC
//! range, latency, mounting sign and zero) stays in `sensors.toml`, which every rig shares.
//!
//! A relative device path is relative to the run directory: `frsba up` resolves the rig into
//! `<run>/rig.toml` (absolute paths) and hands that file to every process, so parallel
//! emulated runs never share a pseudo-terminal's link.
#![cfg_attr(test, allow(clippy::unwrap_used))]

use std::path::{Path, PathBuf};

use frsba_config::{ConfigError, Invalid, Validate, positive};
pub use frsba_sensor::wt931::Axis;
use serde::{Deserialize, Serialize};

/// A whole rig file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    pub rig: RigInfo,
    pub angle: AngleBackend,
    pub valves: ValveBackend,
    pub pressure: PressureBackend,
    /// Present on a hardware-in-the-loop rig: plant-sim presents the simulated actuator as the
    /// devices named by `angle` and `valves`, on pseudo-terminals linked at their ports.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub emulator: Option<EmulatorConfig>,
}

/// What the rig is, for people.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigInfo {
    pub description: String,
}

/// The bending angle's source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case", deny_unknown_fields)]
pub enum AngleBackend {
    /// plant-sim's simulated inclinometer, on the bus.
    Simulated,
    /// A WT931 on a serial port (`frsba-wt931`).
    Wt931 {
        /// Serial device (relative: to the run directory).
        port: PathBuf,
        /// Line speed, bit/s (as set by `frsba wt931 setup`).
        baud: u32,
        /// The inclinometer axis that is the bending angle.
        axis: Axis,
        /// A reading older than this at a sample is stale: the sample has no angle, ms.
        max_age_ms: f64,
    },
}

/// The valves' driver hardware.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ValveBackend {
    /// plant-sim's simulated valves (and their board), on the bus.
    Simulated,
    /// The bridge board on a serial port (docs/hardware.md; `frsba-bridge`).
    Bridge {
        port: PathBuf,
        baud: u32,
        /// The board's watchdog: periods without a valid schedule before both valves close.
        watchdog_periods: u8,
        /// How long the handshake waits for the board's answer, ms.
        hello_timeout_ms: u64,
        /// The board's own hard limit: both valves close above this chamber pressure, kPa —
        /// set above the valve driver's `pressure_limit_kpa` (study.toml), where the driver
        /// vents, so the board acts only when the host's venting has failed.
        pressure_limit_kpa: f64,
    },
    /// Two GPIO lines through the character device, software PWM (`frsba-linux-io`).
    Gpio {
        /// GPIO chip device, e.g. /dev/gpiochip0.
        chip: PathBuf,
        /// Line offsets of the charging and the exhaust valve.
        lines: [u32; 2],
        #[serde(default)]
        active_low: bool,
        /// The PWM thread's own watchdog, periods.
        watchdog_periods: u8,
    },
    /// Two hardware PWM channels through sysfs (`/sys/class/pwm/pwmchipN`).
    SysfsPwm {
        chip: PathBuf,
        /// Channels of the charging and the exhaust valve.
        channels: [u32; 2],
    },
}

/// The chamber and supply pressure's source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PressureBackend {
    /// plant-sim's simulated pressure sensors, on the bus.
    Simulated,
    /// The bridge board's ADC: its samples come with its STATUS frames (valves = bridge).
    Bridge,
    /// Two IIO ADC channels through sysfs.
    Iio {
        /// The IIO device directory, e.g. /sys/bus/iio/devices/iio:device0.
        device: PathBuf,
        /// Channels of the chamber and the supply sensor (`in_voltageK_raw`).
        channels: [u32; 2],
        /// Sensor gain, kPa per mV at the ADC input, per channel.
        gain_kpa_per_mv: [f64; 2],
        /// Sensor offset, kPa at 0 mV, per channel.
        offset_kpa: [f64; 2],
    },
}

/// The emulated devices of a hardware-in-the-loop rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatorConfig {
    /// The emulated WT931's output rate, Hz (its own clock, not the control loop's).
    pub wt931_output_hz: f64,
    /// The emulated board's ADC resolution, bits (what its HELLO_ACK reports; must be the
    /// pressure sensors' `bits` in sensors.toml).
    pub adc_bits: u8,
}

/// The largest board watchdog the bridge protocol accepts, periods.
pub const MAX_WATCHDOG_PERIODS: u8 = 50;

impl RigConfig {
    /// The simulated rig: plant-sim behind the bus (what runs without `--rig`).
    pub fn simulated() -> Self {
        Self {
            rig: RigInfo {
                description: "the simulated actuator (plant-sim) on the bus".into(),
            },
            angle: AngleBackend::Simulated,
            valves: ValveBackend::Simulated,
            pressure: PressureBackend::Simulated,
            emulator: None,
        }
    }

    /// Read and validate a rig file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        frsba_config::load(path)
    }

    /// Every device simulated on the bus: plant-sim is the chain's time master and publishes
    /// the truth.
    pub fn is_simulated(&self) -> bool {
        self.valves == ValveBackend::Simulated
    }

    /// Why the services cannot run this rig yet (None: they can). The single-board backends
    /// (GPIO, sysfs PWM, IIO) exist in `frsba-linux-io` but no service drives them yet; and a
    /// WT931 angle needs the bridge board's clock.
    pub fn unsupported(&self) -> Option<&'static str> {
        match (&self.angle, &self.valves, &self.pressure) {
            (AngleBackend::Simulated, ValveBackend::Simulated, PressureBackend::Simulated) => None,
            (AngleBackend::Wt931 { .. }, ValveBackend::Bridge { .. }, PressureBackend::Bridge) => {
                None
            }
            _ => Some(
                "the services run the simulated rig and the WT931 + bridge board rigs; the \
                 GPIO, sysfs PWM and IIO backends (frsba-linux-io) are not driven by them yet",
            ),
        }
    }

    /// The rig with every relative device path made relative to `dir` (the run directory).
    #[must_use]
    pub fn resolved(&self, dir: &Path) -> Self {
        let at = |p: &PathBuf| {
            if p.is_relative() {
                dir.join(p)
            } else {
                p.clone()
            }
        };
        let mut r = self.clone();
        if let AngleBackend::Wt931 { port, .. } = &mut r.angle {
            *port = at(port);
        }
        match &mut r.valves {
            ValveBackend::Bridge { port, .. } => *port = at(port),
            ValveBackend::Gpio { chip, .. } | ValveBackend::SysfsPwm { chip, .. } => {
                *chip = at(chip)
            }
            ValveBackend::Simulated => {}
        }
        if let PressureBackend::Iio { device, .. } = &mut r.pressure {
            *device = at(device);
        }
        r
    }

    /// The rig as TOML (what `frsba up` writes into the run directory).
    pub fn to_toml(&self) -> String {
        // A struct of strings, numbers, paths and tables always serializes.
        toml::to_string(self).unwrap_or_default()
    }
}

impl Default for RigConfig {
    fn default() -> Self {
        Self::simulated()
    }
}

fn port_ok(field: &str, port: &Path, baud: u32) -> Result<(), Invalid> {
    if port.as_os_str().is_empty() {
        return Err(Invalid::new(
            format!("{field}.port"),
            "\"\"",
            "must name a serial device",
        ));
    }
    if !(1200..=4_000_000).contains(&baud) {
        return Err(Invalid::new(
            format!("{field}.baud"),
            baud,
            "must be 1200..=4000000 bit/s",
        ));
    }
    Ok(())
}

fn watchdog_ok(field: &str, periods: u8) -> Result<(), Invalid> {
    if (1..=MAX_WATCHDOG_PERIODS).contains(&periods) {
        Ok(())
    } else {
        Err(Invalid::new(
            format!("{field}.watchdog_periods"),
            periods,
            format!("must be 1..={MAX_WATCHDOG_PERIODS} control periods"),
        ))
    }
}

impl Validate for RigConfig {
    fn validate(&self) -> Result<(), Invalid> {
        match &self.angle {
            AngleBackend::Simulated => {}
            AngleBackend::Wt931 {
                port,
                baud,
                max_age_ms,
                ..
            } => {
                port_ok("angle", port, *baud)?;
                positive("angle.max_age_ms", *max_age_ms)?;
            }
        }
        match &self.valves {
            ValveBackend::Simulated | ValveBackend::SysfsPwm { .. } => {}
            ValveBackend::Bridge {
                port,
                baud,
                watchdog_periods,
                hello_timeout_ms,
                pressure_limit_kpa,
            } => {
                port_ok("valves", port, *baud)?;
                positive("valves.pressure_limit_kpa", *pressure_limit_kpa)?;
                watchdog_ok("valves", *watchdog_periods)?;
                if *hello_timeout_ms == 0 {
                    return Err(Invalid::new("valves.hello_timeout_ms", 0, "must be > 0"));
                }
            }
            ValveBackend::Gpio {
                lines,
                watchdog_periods,
                ..
            } => {
                if lines[0] == lines[1] {
                    return Err(Invalid::new(
                        "valves.lines",
                        format!("{lines:?}"),
                        "the two valves need two different lines",
                    ));
                }
                watchdog_ok("valves", *watchdog_periods)?;
            }
        }
        if let ValveBackend::SysfsPwm { channels, .. } = &self.valves
            && channels[0] == channels[1]
        {
            return Err(Invalid::new(
                "valves.channels",
                format!("{channels:?}"),
                "the two valves need two different channels",
            ));
        }
        if let PressureBackend::Iio {
            channels,
            gain_kpa_per_mv,
            offset_kpa,
            ..
        } = &self.pressure
        {
            if channels[0] == channels[1] {
                return Err(Invalid::new(
                    "pressure.channels",
                    format!("{channels:?}"),
                    "the chamber and the supply sensor need two different channels",
                ));
            }
            for i in 0..2 {
                frsba_config::finite(
                    &format!("pressure.gain_kpa_per_mv[{i}]"),
                    gain_kpa_per_mv[i],
                )?;
                if gain_kpa_per_mv[i] == 0.0 {
                    return Err(Invalid::new(
                        format!("pressure.gain_kpa_per_mv[{i}]"),
                        0,
                        "must not be 0",
                    ));
                }
                frsba_config::finite(&format!("pressure.offset_kpa[{i}]"), offset_kpa[i])?;
            }
        }
        // The combinations: simulated is all or nothing (plant-sim is one device); the bridge's
        // pressures come with the bridge's frames.
        let simulated = [
            self.angle == AngleBackend::Simulated,
            self.valves == ValveBackend::Simulated,
            self.pressure == PressureBackend::Simulated,
        ];
        if simulated.iter().any(|s| *s) && !simulated.iter().all(|s| *s) {
            let (field, value) = if !simulated[0] {
                ("angle.backend", backend_name_angle(&self.angle))
            } else if !simulated[1] {
                ("valves.backend", backend_name_valves(&self.valves))
            } else {
                ("pressure.backend", backend_name_pressure(&self.pressure))
            };
            return Err(Invalid::new(
                field,
                value,
                "the simulated actuator is one device: angle, valves and pressure are all \
                 \"simulated\" or none is",
            ));
        }
        if self.pressure == PressureBackend::Bridge
            && !matches!(self.valves, ValveBackend::Bridge { .. })
        {
            return Err(Invalid::new(
                "pressure.backend",
                "\"bridge\"",
                format!(
                    "the bridge board's pressures need valves.backend = \"bridge\" (it is {})",
                    backend_name_valves(&self.valves)
                ),
            ));
        }
        if let Some(e) = &self.emulator {
            if !(matches!(self.angle, AngleBackend::Wt931 { .. })
                && matches!(self.valves, ValveBackend::Bridge { .. })
                && self.pressure == PressureBackend::Bridge)
            {
                return Err(Invalid::new(
                    "emulator",
                    "present",
                    "the emulator presents a WT931 and the bridge board: it needs angle = \
                     \"wt931\", valves = \"bridge\" and pressure = \"bridge\"",
                ));
            }
            positive("emulator.wt931_output_hz", e.wt931_output_hz)?;
            if !(2..=16).contains(&e.adc_bits) {
                return Err(Invalid::new(
                    "emulator.adc_bits",
                    e.adc_bits,
                    "must be 2..=16",
                ));
            }
        }
        Ok(())
    }
}

fn backend_name_angle(b: &AngleBackend) -> &'static str {
    match b {
        AngleBackend::Simulated => "\"simulated\"",
        AngleBackend::Wt931 { .. } => "\"wt931\"",
    }
}

fn backend_name_valves(b: &ValveBackend) -> &'static str {
    match b {
        ValveBackend::Simulated => "\"simulated\"",
        ValveBackend::Bridge { .. } => "\"bridge\"",
        ValveBackend::Gpio { .. } => "\"gpio\"",
        ValveBackend::SysfsPwm { .. } => "\"sysfs-pwm\"",
    }
}

fn backend_name_pressure(b: &PressureBackend) -> &'static str {
    match b {
        PressureBackend::Simulated => "\"simulated\"",
        PressureBackend::Bridge => "\"bridge\"",
        PressureBackend::Iio { .. } => "\"iio\"",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rigs_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/rigs")
    }

    fn parse(text: &str) -> Result<RigConfig, ConfigError> {
        frsba_config::from_str(text, Path::new("rig.toml"))
    }

    fn invalid(text: &str) -> Invalid {
        match parse(text).unwrap_err() {
            ConfigError::Invalid { invalid, .. } => invalid,
            e => panic!("not a validation error: {e}"),
        }
    }

    #[test]
    fn every_shipped_rig_loads() {
        let mut names = Vec::new();
        for entry in std::fs::read_dir(rigs_dir()).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                RigConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
                names.push(path.file_name().unwrap().to_string_lossy().into_owned());
            }
        }
        names.sort();
        assert_eq!(
            names,
            [
                "hil.toml",
                "linux-gpio.toml",
                "simulated.toml",
                "uno-wt931.toml"
            ]
        );
        for (name, runs) in [
            ("simulated.toml", true),
            ("hil.toml", true),
            ("uno-wt931.toml", true),
            ("linux-gpio.toml", false),
        ] {
            let rig = RigConfig::load(&rigs_dir().join(name)).unwrap();
            assert_eq!(rig.unsupported().is_none(), runs, "{name}");
        }
        let sim = RigConfig::load(&rigs_dir().join("simulated.toml")).unwrap();
        assert!(sim.is_simulated());
        assert_eq!(sim.angle, RigConfig::simulated().angle);
    }

    const HIL: &str = r#"
        [rig]
        description = "test"
        [angle]
        backend = "wt931"
        port = "hil/wt931"
        baud = 115200
        axis = "pitch"
        max_age_ms = 20.0
        [valves]
        backend = "bridge"
        port = "/dev/ttyACM0"
        baud = 250000
        watchdog_periods = 2
        hello_timeout_ms = 500
        pressure_limit_kpa = 180.0
        [pressure]
        backend = "bridge"
        [emulator]
        wt931_output_hz = 200.0
        adc_bits = 14
    "#;

    #[test]
    fn relative_ports_resolve_to_the_run_directory_and_absolute_ones_stay() {
        let rig = parse(HIL).unwrap();
        assert!(!rig.is_simulated());
        let r = rig.resolved(Path::new("/runs/7"));
        let AngleBackend::Wt931 { port, .. } = &r.angle else {
            panic!()
        };
        assert_eq!(port, Path::new("/runs/7/hil/wt931"));
        let ValveBackend::Bridge { port, .. } = &r.valves else {
            panic!()
        };
        assert_eq!(port, Path::new("/dev/ttyACM0"));
        // What `frsba up` writes reads back as the same rig.
        assert_eq!(parse(&r.to_toml()).unwrap(), r);
    }

    #[test]
    fn bad_values_name_their_field_and_value() {
        let e = invalid(&HIL.replace("watchdog_periods = 2", "watchdog_periods = 0"));
        assert_eq!(
            (e.field.as_str(), e.value.as_str()),
            ("valves.watchdog_periods", "0")
        );
        let e = invalid(&HIL.replace("baud = 115200", "baud = 12"));
        assert_eq!((e.field.as_str(), e.value.as_str()), ("angle.baud", "12"));
        let e = invalid(&HIL.replace("max_age_ms = 20.0", "max_age_ms = -1.0"));
        assert_eq!(e.field, "angle.max_age_ms");
        let e = invalid(&HIL.replace("adc_bits = 14", "adc_bits = 40"));
        assert_eq!(e.field, "emulator.adc_bits");
        // A simulated angle with hardware valves: one device cannot be half simulated.
        let half = HIL
            .replace(
                "backend = \"wt931\"\n        port = \"hil/wt931\"\n        baud = 115200\n        axis = \"pitch\"\n        max_age_ms = 20.0",
                "backend = \"simulated\"",
            )
            .replace("[emulator]\n        wt931_output_hz = 200.0\n        adc_bits = 14", "");
        let e = invalid(&half);
        assert_eq!(e.field, "valves.backend");
        // The bridge's pressures without the bridge.
        let e = invalid(&HIL.replace(
            "backend = \"bridge\"\n        port = \"/dev/ttyACM0\"\n        baud = 250000\n        watchdog_periods = 2\n        hello_timeout_ms = 500\n        pressure_limit_kpa = 180.0",
            "backend = \"sysfs-pwm\"\n        chip = \"/sys/class/pwm/pwmchip0\"\n        channels = [0, 1]",
        ));
        assert_eq!(e.field, "pressure.backend");
    }

    #[test]
    fn unknown_backends_and_fields_are_parse_errors_naming_the_line() {
        for text in [
            HIL.replace("backend = \"wt931\"", "backend = \"wt901\""),
            HIL.replace(
                "axis = \"pitch\"",
                "axis = \"pitch\"\n        parity = \"odd\"",
            ),
        ] {
            match parse(&text).unwrap_err() {
                ConfigError::Parse { line, .. } => assert!(line > 1),
                e => panic!("not a parse error: {e}"),
            }
        }
    }
}
