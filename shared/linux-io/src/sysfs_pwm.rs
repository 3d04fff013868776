//! Valves on two hardware PWM channels through the kernel's sysfs PWM interface.
//!
//! A PWM controller shows as `/sys/class/pwm/pwmchipN`; channel `M` appears as the directory
//! `pwmM` once `M` is written to the chip's `export`, with the attributes `period` and
//! `duty_cycle` (both ns) and `enable` (0 or 1). The hardware then produces the carrier by
//! itself, so no thread of ours has to be on time for each edge: the host only writes a new
//! duty when the controller commands one.
//!
//! What this gives up against the coil schedule of [`frsba_valve::PwmGenerator`]: the hardware
//! carrier runs free, not locked to the control windows, and most controllers apply a new
//! `duty_cycle` at the end of the running period (some immediately, with a glitch); so a duty
//! takes effect up to one carrier period (16.7 ms at 60 Hz) after it is written, like a duty
//! latched at the next carrier edge in the generator, but at an instant the host does not know.
//! A safety cut must therefore use [`SysfsPwm::all_off`], not a duty of 0.
//!
//! The kernel refuses (`EINVAL`) any state whose `duty_cycle` exceeds its `period`, and any
//! state with a `period` of 0; a freshly exported channel has both at 0. [`duty_first`] picks
//! the order of the two writes so that every intermediate state is one the kernel accepts.

use std::fs::OpenOptions;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How long [`SysfsPwm::open`] waits for a channel's directory to appear (and become writable:
/// udev may change its group a moment after the kernel creates it) after `export`.
pub const DEFAULT_EXPORT_TIMEOUT: Duration = Duration::from_secs(1);

/// How often the export handshake looks for the channel's directory.
const EXPORT_POLL: Duration = Duration::from_millis(10);

/// Why a sysfs PWM channel could not be set up or written. Every I/O variant names the file,
/// and a failed write names the value it tried, so `EINVAL` from the kernel can be read.
#[derive(Debug, thiserror::Error)]
pub enum SysfsPwmError {
    #[error("carrier_hz = {0}: must be finite, > 0 and give a period of at least 1 ns")]
    CarrierHz(f64),
    #[error("channels = {0:?}: the two valves need two different channels")]
    SameChannel([u32; 2]),
    #[error("cannot write {value:?} to {}: {source}", path.display())]
    Write {
        path: PathBuf,
        value: String,
        #[source]
        source: io::Error,
    },
    #[error("cannot read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{}: found {text:?}, expected an unsigned integer", path.display())]
    Parse { path: PathBuf, text: String },
    #[error(
        "{} did not appear (writable) within {} ms of writing {channel} to {}{}",
        dir.display(),
        waited.as_millis(),
        export.display(),
        last_error.as_ref().map(|e| format!(" (last: {e})")).unwrap_or_default()
    )]
    ExportTimeout {
        channel: u32,
        dir: PathBuf,
        export: PathBuf,
        waited: Duration,
        last_error: Option<io::Error>,
    },
}

/// The period, ns, of a carrier at `carrier_hz`, rounded to the nearest ns (60 Hz →
/// 16 666 667 ns).
pub fn period_ns_from_hz(carrier_hz: f64) -> Result<u64, SysfsPwmError> {
    if !(carrier_hz.is_finite() && carrier_hz > 0.0) {
        return Err(SysfsPwmError::CarrierHz(carrier_hz));
    }
    let period = (1e9 / carrier_hz).round();
    // At most a ~584-year period fits in u64 ns; anything near is a typo, not a valve.
    if !(1.0..=1e18).contains(&period) {
        return Err(SysfsPwmError::CarrierHz(carrier_hz));
    }
    Ok(period as u64)
}

/// `duty_cycle`, ns, for a duty in `[0, 1]` of `period_ns`: clamped (non-finite = 0, as the
/// valve driver reads it), rounded, never above the period.
pub fn duty_ns_from_duty(duty: f64, period_ns: u64) -> u64 {
    let ns = (frsba_valve::sanitize_duty(duty) * period_ns as f64).round();
    (ns as u64).min(period_ns)
}

/// Whether to write `duty_cycle` before `period` when going from the kernel's current
/// `(period, duty)` to a new one, so that both intermediate states are accepted (duty ≤
/// period, period > 0).
///
/// Duty first whenever the new duty fits the current period (it also stops a leftover pulse
/// train before the period changes); otherwise period first, which is then safe because the
/// new period exceeds the new duty, which exceeds the current period, which bounds the current
/// duty — or the current period is 0, and so is its duty.
pub fn duty_first(current_period_ns: u64, new_duty_ns: u64) -> bool {
    current_period_ns > 0 && new_duty_ns <= current_period_ns
}

#[derive(Debug)]
struct Channel {
    number: u32,
    dir: PathBuf,
    /// The `duty_cycle` last written successfully; `None` after a failed write (unknown).
    duty_ns: Option<u64>,
    /// The `enable` last written successfully; `None` after a failed write.
    enabled: Option<bool>,
}

/// Two hardware PWM channels (index 0 charging valve, 1 exhaust valve) at one carrier period.
#[derive(Debug)]
pub struct SysfsPwm {
    chip_dir: PathBuf,
    period_ns: u64,
    channels: [Channel; 2],
}

impl SysfsPwm {
    /// Export (when absent) and configure channels `channels` of the PWM chip at `chip_dir`
    /// (`/sys/class/pwm/pwmchipN`, a parameter so tests run on a fake tree) for a carrier at
    /// `carrier_hz`, duty 0, enabled: the valves are closed and the carrier runs.
    pub fn open(
        chip_dir: impl Into<PathBuf>,
        channels: [u32; 2],
        carrier_hz: f64,
    ) -> Result<Self, SysfsPwmError> {
        Self::open_with_timeout(chip_dir, channels, carrier_hz, DEFAULT_EXPORT_TIMEOUT)
    }

    /// [`open`](Self::open) with the export handshake bounded by `export_timeout`.
    pub fn open_with_timeout(
        chip_dir: impl Into<PathBuf>,
        channels: [u32; 2],
        carrier_hz: f64,
        export_timeout: Duration,
    ) -> Result<Self, SysfsPwmError> {
        let period_ns = period_ns_from_hz(carrier_hz)?;
        if channels[0] == channels[1] {
            return Err(SysfsPwmError::SameChannel(channels));
        }
        let chip_dir = chip_dir.into();
        let channel = |number: u32| Channel {
            number,
            dir: chip_dir.join(format!("pwm{number}")),
            duty_ns: None,
            enabled: None,
        };
        let mut pwm = Self {
            channels: [channel(channels[0]), channel(channels[1])],
            chip_dir,
            period_ns,
        };
        for v in 0..2 {
            pwm.export(v, export_timeout)?;
            pwm.configure(v)?;
        }
        Ok(pwm)
    }

    /// The carrier period written to both channels, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The `duty_cycle` of each channel as last written, ns (`None`: unknown after an error).
    pub fn duty_ns(&self) -> [Option<u64>; 2] {
        [self.channels[0].duty_ns, self.channels[1].duty_ns]
    }

    /// Apply `duty` (index 0 charging, 1 exhaust; clamped to `[0, 1]`, non-finite = 0) to the
    /// channels, enabling a channel that [`all_off`](Self::all_off) disabled. Only changed
    /// values are written (one or two syscalls per control period at most).
    pub fn set_duties(&mut self, duty: [f64; 2]) -> Result<(), SysfsPwmError> {
        for v in 0..2 {
            let duty_ns = duty_ns_from_duty(duty[v], self.period_ns);
            self.write_duty(v, duty_ns)?;
            self.write_enable(v, true)?;
        }
        Ok(())
    }

    /// Both valves off now: duty 0 (a defined low level while enabled), then disabled (which
    /// most controllers apply at once, without waiting for the period's end). Both channels are
    /// attempted even if the first fails; the first error is returned.
    pub fn all_off(&mut self) -> Result<(), SysfsPwmError> {
        let mut first_error = None;
        for v in 0..2 {
            // Disable even when the duty write failed: either one stops the valve.
            let duty = self.write_duty(v, 0);
            let enable = self.write_enable(v, false);
            for result in [duty, enable] {
                if let Err(e) = result {
                    first_error.get_or_insert(e);
                }
            }
        }
        first_error.map_or(Ok(()), Err)
    }

    fn export(&self, v: usize, timeout: Duration) -> Result<(), SysfsPwmError> {
        let ch = &self.channels[v];
        let period = ch.dir.join("period");
        if ch.dir.is_dir() {
            return Ok(());
        }
        let export = self.chip_dir.join("export");
        if let Err(e) = write_attr(&export, &ch.number.to_string()) {
            // Another process may have exported it in between (EBUSY); its directory decides.
            if !ch.dir.is_dir() {
                return Err(e);
            }
        }
        let started = Instant::now();
        loop {
            let last_error = match OpenOptions::new().write(true).open(&period) {
                Ok(_) => return Ok(()),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::NotFound | io::ErrorKind::PermissionDenied
                    ) =>
                {
                    e
                }
                Err(source) => {
                    return Err(SysfsPwmError::Read {
                        path: period,
                        source,
                    });
                }
            };
            let waited = started.elapsed();
            if waited >= timeout {
                return Err(SysfsPwmError::ExportTimeout {
                    channel: ch.number,
                    dir: ch.dir.clone(),
                    export,
                    waited,
                    last_error: Some(last_error),
                });
            }
            std::thread::sleep(EXPORT_POLL.min(timeout - waited));
        }
    }

    /// Period, duty 0 and enable, in an order the kernel accepts from whatever state the
    /// channel was left in (a fresh export, another carrier, a crashed run's open valve).
    fn configure(&mut self, v: usize) -> Result<(), SysfsPwmError> {
        let dir = &self.channels[v].dir;
        let current_period_ns = read_u64(&dir.join("period"))?;
        let period_path = dir.join("period");
        if duty_first(current_period_ns, 0) {
            self.write_duty(v, 0)?;
            write_attr(&period_path, &self.period_ns.to_string())?;
        } else {
            write_attr(&period_path, &self.period_ns.to_string())?;
            self.write_duty(v, 0)?;
        }
        self.write_enable(v, true)
    }

    fn write_duty(&mut self, v: usize, duty_ns: u64) -> Result<(), SysfsPwmError> {
        let ch = &mut self.channels[v];
        if ch.duty_ns == Some(duty_ns) {
            return Ok(());
        }
        ch.duty_ns = None;
        write_attr(&ch.dir.join("duty_cycle"), &duty_ns.to_string())?;
        ch.duty_ns = Some(duty_ns);
        Ok(())
    }

    fn write_enable(&mut self, v: usize, enabled: bool) -> Result<(), SysfsPwmError> {
        let ch = &mut self.channels[v];
        if ch.enabled == Some(enabled) {
            return Ok(());
        }
        ch.enabled = None;
        write_attr(&ch.dir.join("enable"), if enabled { "1" } else { "0" })?;
        ch.enabled = Some(enabled);
        Ok(())
    }
}

impl Drop for SysfsPwm {
    /// Valves off. The channels stay exported: unexporting hands the pin back to the chip's
    /// default, which is not ours to know.
    fn drop(&mut self) {
        // Nothing is left to report an error to; all_off already tried both channels.
        let _ = self.all_off();
    }
}

/// Write `value` to a sysfs attribute in one `write` (sysfs takes one value per write).
fn write_attr(path: &Path, value: &str) -> Result<(), SysfsPwmError> {
    let error = |source| SysfsPwmError::Write {
        path: path.to_path_buf(),
        value: value.to_owned(),
        source,
    };
    // No create: a missing attribute is an error, not a new file. Truncate: what `echo >`
    // does; sysfs ignores it, and a fake tree needs it.
    let mut file = OpenOptions::new()
        .write(true)
        .truncate(true)
        .open(path)
        .map_err(error)?;
    file.write_all(value.as_bytes()).map_err(error)
}

fn read_u64(path: &Path) -> Result<u64, SysfsPwmError> {
    let text = std::fs::read_to_string(path).map_err(|source| SysfsPwmError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    text.trim().parse().map_err(|_| SysfsPwmError::Parse {
        path: path.to_path_buf(),
        text,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::TempTree;

    const P60: &str = "16666667";

    /// The files the kernel creates for an exported channel.
    fn add_channel(tree: &TempTree, m: u32, period: &str, duty: &str, enable: &str) {
        tree.write(&format!("pwm{m}/period"), period);
        tree.write(&format!("pwm{m}/duty_cycle"), duty);
        tree.write(&format!("pwm{m}/enable"), enable);
        tree.write(&format!("pwm{m}/polarity"), "normal\n");
    }

    /// A chip with `npwm` channels and none exported.
    fn chip(tag: &str) -> TempTree {
        let tree = TempTree::new(&format!("pwm-{tag}"));
        tree.write("export", "");
        tree.write("unexport", "");
        tree.write("npwm", "2\n");
        tree
    }

    fn state(tree: &TempTree, m: u32) -> [String; 3] {
        ["period", "duty_cycle", "enable"].map(|f| tree.read(&format!("pwm{m}/{f}")))
    }

    #[test]
    fn period_and_duty_in_ns() {
        assert_eq!(period_ns_from_hz(60.0).unwrap(), 16_666_667);
        assert_eq!(period_ns_from_hz(1000.0).unwrap(), 1_000_000);
        for bad in [0.0, -60.0, f64::NAN, f64::INFINITY, 1e10, 1e-10] {
            assert!(period_ns_from_hz(bad).is_err(), "{bad}");
        }
        let p = 16_666_667;
        assert_eq!(duty_ns_from_duty(0.5, p), 8_333_334);
        assert_eq!(duty_ns_from_duty(1.0, p), p);
        assert_eq!(duty_ns_from_duty(7.0, p), p);
        assert_eq!(duty_ns_from_duty(-1.0, p), 0);
        assert_eq!(duty_ns_from_duty(f64::NAN, p), 0);
    }

    /// Every (current, new) pair: the writes in `duty_first`'s order pass through states the
    /// kernel accepts, starting from any state it could hold (duty ≤ period, or both 0).
    #[test]
    fn write_order_never_breaks_the_kernels_rule() {
        let accepted = |period: u64, duty: u64| period > 0 && duty <= period;
        let values = [0, 1, 5, 10, 16_666_667, 20_000_000];
        for p in values {
            for d in values.into_iter().filter(|&d| d <= p) {
                for new_p in values.into_iter().filter(|&v| v > 0) {
                    for new_d in values.into_iter().filter(|&v| v <= new_p) {
                        let middle = if duty_first(p, new_d) {
                            (p, new_d)
                        } else {
                            (new_p, d)
                        };
                        assert!(
                            accepted(middle.0, middle.1),
                            "({p}, {d}) → ({new_p}, {new_d}) via {middle:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn open_exports_the_absent_channel_and_configures_both() {
        let tree = chip("export");
        add_channel(&tree, 0, "0\n", "0\n", "0\n");
        // The kernel's side of the handshake: pwm1 appears a while after "1" is written.
        let root = tree.path().to_path_buf();
        let kernel = std::thread::spawn(move || {
            let export = root.join("export");
            for _ in 0..500 {
                if std::fs::read_to_string(&export).unwrap() == "1" {
                    std::thread::sleep(Duration::from_millis(30));
                    let dir = root.join("pwm1");
                    std::fs::create_dir(&dir).unwrap();
                    for (f, v) in [("duty_cycle", "0\n"), ("enable", "0\n"), ("period", "0\n")] {
                        std::fs::write(dir.join(f), v).unwrap();
                    }
                    return true;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            false
        });
        let mut pwm = SysfsPwm::open(tree.path(), [0, 1], 60.0).unwrap();
        assert!(
            kernel.join().unwrap(),
            "open never wrote the channel to export"
        );
        assert_eq!(tree.read("export"), "1");
        assert_eq!(pwm.period_ns(), 16_666_667);
        for m in 0..2 {
            assert_eq!(state(&tree, m), [P60, "0", "1"], "pwm{m}");
        }

        pwm.set_duties([0.5, 1.0]).unwrap();
        assert_eq!(state(&tree, 0), [P60, "8333334", "1"]);
        assert_eq!(state(&tree, 1), [P60, P60, "1"]);
        assert_eq!(pwm.duty_ns(), [Some(8_333_334), Some(16_666_667)]);

        pwm.set_duties([f64::NAN, 2.0]).unwrap();
        assert_eq!(state(&tree, 0), [P60, "0", "1"]);
        assert_eq!(state(&tree, 1), [P60, P60, "1"]);

        pwm.all_off().unwrap();
        for m in 0..2 {
            assert_eq!(state(&tree, m), [P60, "0", "0"], "pwm{m}");
        }

        // A duty after all_off enables again.
        pwm.set_duties([0.25, 0.0]).unwrap();
        assert_eq!(state(&tree, 0), [P60, "4166667", "1"]);
        assert_eq!(state(&tree, 1), [P60, "0", "1"]);

        drop(pwm);
        for m in 0..2 {
            assert_eq!(state(&tree, m), [P60, "0", "0"], "pwm{m} after drop");
        }
        // Present channels are not exported again.
        assert_eq!(tree.read("export"), "1");
    }

    #[test]
    fn a_crashed_runs_open_valve_is_closed_at_open() {
        let tree = chip("leftover");
        // 50 Hz carrier at 95 %, enabled: the new period is below the old duty.
        add_channel(&tree, 0, "20000000\n", "19000000\n", "1\n");
        add_channel(&tree, 1, "1000\n", "1000\n", "1\n");
        let _pwm = SysfsPwm::open(tree.path(), [0, 1], 60.0).unwrap();
        for m in 0..2 {
            assert_eq!(state(&tree, m), [P60, "0", "1"], "pwm{m}");
        }
    }

    #[test]
    fn export_times_out_naming_the_directory() {
        let tree = chip("timeout");
        add_channel(&tree, 0, "0\n", "0\n", "0\n");
        let err = SysfsPwm::open_with_timeout(tree.path(), [0, 1], 60.0, Duration::from_millis(50))
            .unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, SysfsPwmError::ExportTimeout { channel: 1, .. }),
            "{msg}"
        );
        assert!(
            msg.contains(&tree.path().join("pwm1").display().to_string()),
            "{msg}"
        );
        assert!(msg.contains("export"), "{msg}");
    }

    #[test]
    fn write_errors_name_the_file_the_value_and_the_os_error() {
        let tree = chip("write-error");
        add_channel(&tree, 0, "0\n", "0\n", "0\n");
        add_channel(&tree, 1, "0\n", "0\n", "0\n");
        // A directory where the attribute should be: EISDIR even for root.
        let enable = tree.path().join("pwm1/enable");
        std::fs::remove_file(&enable).unwrap();
        std::fs::create_dir(&enable).unwrap();
        let msg = SysfsPwm::open(tree.path(), [0, 1], 60.0)
            .unwrap_err()
            .to_string();
        assert!(msg.contains(&enable.display().to_string()), "{msg}");
        assert!(msg.contains("\"1\""), "{msg}");
        assert!(msg.contains("os error"), "{msg}");

        // A missing attribute is not created.
        let tree = chip("missing");
        add_channel(&tree, 0, "0\n", "0\n", "0\n");
        add_channel(&tree, 1, "0\n", "0\n", "0\n");
        std::fs::remove_file(tree.path().join("pwm0/duty_cycle")).unwrap();
        let msg = SysfsPwm::open(tree.path(), [0, 1], 60.0)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("pwm0/duty_cycle"), "{msg}");
        assert!(msg.contains("\"0\""), "{msg}");
        assert!(!tree.path().join("pwm0/duty_cycle").exists());
    }

    #[test]
    fn malformed_period_and_bad_arguments_are_refused() {
        let tree = chip("malformed");
        add_channel(&tree, 0, "lots\n", "0\n", "0\n");
        add_channel(&tree, 1, "0\n", "0\n", "0\n");
        let msg = SysfsPwm::open(tree.path(), [0, 1], 60.0)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("pwm0/period"), "{msg}");
        assert!(msg.contains("\"lots\\n\""), "{msg}");
        assert!(matches!(
            SysfsPwm::open(tree.path(), [1, 1], 60.0),
            Err(SysfsPwmError::SameChannel([1, 1]))
        ));
        assert!(matches!(
            SysfsPwm::open(tree.path(), [0, 1], 0.0),
            Err(SysfsPwmError::CarrierHz(_))
        ));
    }

    #[test]
    fn all_off_tries_both_channels_when_one_fails() {
        let tree = chip("all-off");
        add_channel(&tree, 0, "0\n", "0\n", "0\n");
        add_channel(&tree, 1, "0\n", "0\n", "0\n");
        let mut pwm = SysfsPwm::open(tree.path(), [0, 1], 60.0).unwrap();
        pwm.set_duties([0.5, 0.5]).unwrap();
        let duty0 = tree.path().join("pwm0/duty_cycle");
        std::fs::remove_file(&duty0).unwrap();
        std::fs::create_dir(&duty0).unwrap();
        let msg = pwm.all_off().unwrap_err().to_string();
        assert!(msg.contains("pwm0/duty_cycle"), "{msg}");
        assert_eq!(tree.read("pwm0/enable"), "0");
        assert_eq!(state(&tree, 1), [P60, "0", "0"]);
        assert_eq!(pwm.duty_ns()[0], None);
    }
}
