//! How each topic is described in the MCAP file: a `ros2msg` schema (the ROS 2 `.msg` text, with
//! the nested types appended after `MSG:` separators, as `ros2 bag` writes them) and CDR
//! messages (`message_encoding = "cdr"`, little-endian, with the 4-byte encapsulation header).
//!
//! Why this pair: it is the one the standard tools all decode without help — Foxglove, the ROS 2
//! bag tools, Rerun's MCAP import and the Python `mcap-ros2-support` decoder read the field names
//! and values from the schema alone. The wire structs are `#[repr(C)]` with explicit padding;
//! the padding fields are not serialized (`#[serde(skip)]`), so the `.msg` lists exactly the
//! serialized fields in declaration order. A 2-D array (a coil schedule's edges, `[[f64; 8]; 2]`)
//! is a `float64[16]` in the schema: CDR writes fixed arrays without a length, so the bytes are
//! the same (valve 0's eight edges, then valve 1's).
//!
//! The log channel ([`topic::LOG`]) is not a frsba type: its schema is ROS 2's own
//! `rcl_interfaces/msg/Log` ([`LOG_SCHEMA_NAME`]), which Foxglove's Log panel, `ros2 bag` and
//! the ROS 2 tools show as a log, whatever the topic is called.

use frsba_wire::topic;

/// Every channel of a segment: the data topics ([`topic::ALL`]) and the processes' log.
pub const CHANNELS: [&str; 8] = [
    topic::EPISODE,
    topic::RAW,
    topic::TRUTH,
    topic::MEASUREMENT,
    topic::COMMAND,
    topic::COILS,
    topic::FIT,
    topic::LOG,
];

/// The schema of the log channel.
pub const LOG_SCHEMA_NAME: &str = "rcl_interfaces/msg/Log";

const LOG: &str = "\
# A warning or an error a frsba process logged: ROS 2's rcl_interfaces/msg/Log.
byte DEBUG=10
byte INFO=20
byte WARN=30
byte ERROR=40
byte FATAL=50
builtin_interfaces/Time stamp  # CLOCK_REALTIME when it was logged
uint8 level
string name                    # the process: plant-sim, sensor, controller, ident, ...
string msg                     # the message with its fields (text key=value ...)
string file                    # empty
string function                # empty
uint32 line                    # 0
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

/// The ROS package the message types are named in.
pub const PACKAGE: &str = "frsba_msgs";

const HEADER: &str = "\
# Common header of every frsba sample.
uint64 seq             # control-sample index k within the episode
uint64 sample_time_ns  # k * Ts
uint64 episode         # episode id (0 = none)
uint32 source_id       # 1 plant-sim, 2 sensor, 3 controller, 4 valve-driver, 5 ident, 6 orchestrator
uint32 source_pid      # process id of the publisher (a restarted process is a new one)
uint64 stamp_ns        # CLOCK_MONOTONIC at publication
uint64 pub_seq         # running count of the publisher's samples on this topic
";

const MODEL: &str = "\
# The controller's plant model (gamma = a0, a1, b0, kv*kappa/kappa_hat, gamma4*udz; docs/model.md 1.7).
float64[5] gamma_nominal
float64[5] gamma_min
float64[5] gamma_max
float64 offset_deg
float64 udz
float64 u_min
float64 u_sat
float64 charge_kappa_kpa_m2_kg   # kappa_hat = R*T*Cf*Av/(Sp*V) of the charging valve, kPa*m^2/kg
float64 exhaust_kappa_kpa_m2_kg  # of the exhaust valve
float64 temperature_k
";

/// One topic's schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSchema {
    pub topic: &'static str,
    /// e.g. `frsba_msgs/msg/MeasurementSample`.
    pub name: String,
    /// The `ros2msg` schema text.
    pub text: String,
}

fn definition(body: &str, nested: &[(&str, &str)]) -> String {
    let mut text = body.to_string();
    for (name, def) in nested {
        text.push_str(
            "================================================================================\n",
        );
        text.push_str(&format!("MSG: {PACKAGE}/{name}\n"));
        text.push_str(def);
    }
    text
}

fn schema(topic: &'static str, type_name: &str, body: &str, with_model: bool) -> TopicSchema {
    let mut nested = vec![("Header", HEADER)];
    if with_model {
        nested.push(("ModelWire", MODEL));
    }
    TopicSchema {
        topic,
        name: format!("{PACKAGE}/msg/{type_name}"),
        text: definition(body, &nested),
    }
}

/// The schema of `topic` (one of [`CHANNELS`]).
pub fn for_topic(name: &str) -> Option<TopicSchema> {
    let s = match name {
        topic::LOG => TopicSchema {
            topic: topic::LOG,
            name: LOG_SCHEMA_NAME.to_string(),
            text: LOG.to_string(),
        },
        topic::RAW => schema(
            topic::RAW,
            "RawSample",
            "\
# Raw sensor readings of sample k, as the hardware delivers them.
frsba_msgs/Header header
float64 time_s
int16 angle_counts             # WT931: deg = counts / 32768 * 180
uint16 chamber_pressure_counts
uint16 supply_pressure_counts
",
            false,
        ),
        topic::TRUTH => schema(
            topic::TRUTH,
            "TruthSample",
            "\
# The simulator's true state at sample k (never used for control).
frsba_msgs/Header header
float64 time_s
float64 angle_deg
float64 rate_dps
float64 pressure_kpa
float64 supply_kpa
float64[2] mass_flow_kg_s      # charge, exhaust
uint8[2] valve_open
uint32 deadline_misses # real time: windows so far whose coil schedule came too late
",
            false,
        ),
        topic::MEASUREMENT => schema(
            topic::MEASUREMENT,
            "MeasurementSample",
            "\
# Calibrated measurement of sample k with the angular-rate estimate.
frsba_msgs/Header header
float64 time_s
float64 angle_deg
float64 rate_dps
float64 chamber_kpa
float64 supply_kpa
",
            false,
        ),
        topic::COMMAND => schema(
            topic::COMMAND,
            "CommandSample",
            "\
# The controller's command for window k and what it computed on the way.
frsba_msgs/Header header
uint64 measurement_seq
float64[2] duty                # charge, exhaust; 0..1
float64 desired_pressure_kpa
float64 s1
float64 s2
float64[5] gamma_hat
float64[4] reference           # theta_d (deg), its 1st..3rd derivatives; or the desired pressure
uint8 mode                     # 1 charge, 2 exhaust, 3 hold
",
            false,
        ),
        topic::COILS => schema(
            topic::COILS,
            "CoilSample",
            "\
# The coil schedule the valve driver applied in window k, and its safety state.
frsba_msgs/Header header
float64 t_start_s
float64 t_end_s
float64[16] edge_time_s        # valve 0's 8 edges, then valve 1's
uint8[16] edge_on
uint8[2] initial_on
uint8[2] n_edges
float64[2] applied_duty        # after the safety limits
uint8 safety_state             # 0 normal, 1 watchdog, 2 over-pressure, 3 fault
",
            false,
        ),
        topic::EPISODE => schema(
            topic::EPISODE,
            "EpisodeSample",
            "\
# An episode: every service resets and runs it from sample 0.
frsba_msgs/Header header
uint64 seed
uint64 n_samples
frsba_msgs/ModelWire model
float64[3] pid_gains           # kp, ki, kd
uint8[16] trajectory           # NUL-padded ASCII
uint8 kind                     # 0 idle, 1 tracking, 2 excitation, 3 relay, 4 bench, 5 staircase
uint8 controller               # 1 PID, 2 SMC, 3 ARC
uint8 signal                   # excitation: 1 Data 1, 2 Data 2
uint8 bench_valve              # bench: 0 charging, 1 exhaust
uint64 precharge_samples
uint8 clock                    # 0 lockstep, 1 real time
uint64 start_ns
float64[2] signal_range_kpa    # excitation: the multi-sine's min, max (kPa); 0, 0: study.toml's
float64 bench_start_kpa        # bench: the chamber pressure the run starts from
float64 bench_duty             # bench: the run's fixed duty, 0..1
float64 bench_span_kpa         # bench: the run ends once the reading moved this far
uint64 bench_hold_samples      # bench: both valves closed this long at the start pressure
uint64 bench_period_samples    # bench: samples between two samples on a carrier edge
uint64 bench_max_blocks        # bench: at most this many blocks of bench_period_samples
uint64 bench_reach_timeout_samples  # bench: the reach phase gives up after this many
float64 staircase_step_kpa     # staircase: pressure between two levels
uint64 staircase_levels        # staircase: levels 0, step, ..., (levels - 1) step
uint64 staircase_hold_samples  # staircase: samples each level is held
",
            true,
        ),
        topic::FIT => schema(
            topic::FIT,
            "FitSample",
            "\
# One sample of an identification record with the identified model's simulated output.
frsba_msgs/Header header
float64 time_s
float64 pressure_kpa
float64 angle_deg
float64 model_angle_deg
float64 fit_pct
uint8 record                   # 1 Data 1, 2 Data 2
",
            false,
        ),
        _ => return None,
    };
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_wire::{
        CoilSample, CommandSample, EpisodeSample, FitSample, MeasurementSample, RawSample,
        TruthSample,
    };

    /// The CDR size of a message that the schema text describes: a small reader of the `.msg`
    /// grammar the schemas use (primitives, fixed arrays, nested frsba types), aligning each
    /// primitive to its size from the start of the payload, as CDR does.
    fn cdr_size(text: &str) -> usize {
        let parts: Vec<&str> = text.split("================================================================================\n").collect();
        let mut defs = std::collections::BTreeMap::new();
        for part in &parts[1..] {
            let (first, rest) = part.split_once('\n').unwrap();
            defs.insert(
                first.trim_start_matches("MSG: ").to_string(),
                rest.to_string(),
            );
        }
        fn walk(body: &str, defs: &std::collections::BTreeMap<String, String>, at: &mut usize) {
            for line in body.lines() {
                let line = line.split('#').next().unwrap().trim();
                if line.is_empty() {
                    continue;
                }
                let ty = line.split_whitespace().next().unwrap();
                let (base, count) = match ty.split_once('[') {
                    Some((b, n)) => (b, n.trim_end_matches(']').parse::<usize>().unwrap()),
                    None => (ty, 1),
                };
                let size = match base {
                    "float64" | "uint64" | "int64" => 8,
                    "uint32" | "int32" | "float32" => 4,
                    "uint16" | "int16" => 2,
                    "uint8" | "int8" | "bool" => 1,
                    nested => {
                        for _ in 0..count {
                            walk(&defs[nested], defs, at);
                        }
                        continue;
                    }
                };
                *at = at.div_ceil(size) * size + size * count;
            }
        }
        let mut at = 0;
        walk(parts[0], &defs, &mut at);
        at
    }

    fn encoded_len<T: serde::Serialize>(v: &T) -> usize {
        crate::codec::encode(v).unwrap().len() - 4
    }

    #[test]
    fn every_topic_has_a_schema_whose_layout_matches_the_encoded_bytes() {
        let lens = [
            (topic::RAW, encoded_len(&RawSample::default())),
            (topic::TRUTH, encoded_len(&TruthSample::default())),
            (
                topic::MEASUREMENT,
                encoded_len(&MeasurementSample::default()),
            ),
            (topic::COMMAND, encoded_len(&CommandSample::default())),
            (topic::COILS, encoded_len(&CoilSample::default())),
            (topic::EPISODE, encoded_len(&EpisodeSample::default())),
            (topic::FIT, encoded_len(&FitSample::default())),
        ];
        for t in topic::ALL {
            let s = for_topic(t).unwrap();
            let want = lens.iter().find(|(n, _)| *n == t).unwrap().1;
            // CDR pads the payload to a multiple of 4 at the end; the schema ends where the
            // last field ends.
            let got = cdr_size(&s.text);
            assert!(
                want == got || want == got.div_ceil(4) * 4,
                "{t}: schema says {got} bytes, CDR wrote {want}"
            );
        }
        assert!(for_topic("frsba/nope").is_none());
    }

    /// The log's schema lists the fields [`crate::codec::encode_log_into`] writes, in its
    /// order, with the ROS 2 level constants the wire uses.
    #[test]
    fn the_log_schema_is_rcl_interfaces_log() {
        let s = for_topic(topic::LOG).unwrap();
        assert_eq!(s.name, "rcl_interfaces/msg/Log");
        let (body, nested) = s.text.split_once(&"=".repeat(80)).unwrap();
        let fields: Vec<(&str, &str)> = body
            .lines()
            .map(|l| l.split('#').next().unwrap().trim())
            .filter(|l| !l.is_empty())
            .map(|l| l.split_once(' ').unwrap())
            .collect();
        use frsba_wire::log_level;
        assert_eq!(
            [
                log_level::DEBUG,
                log_level::INFO,
                log_level::WARN,
                log_level::ERROR
            ],
            [10, 20, 30, 40]
        );
        assert_eq!(
            fields,
            [
                ("byte", "DEBUG=10"),
                ("byte", "INFO=20"),
                ("byte", "WARN=30"),
                ("byte", "ERROR=40"),
                ("byte", "FATAL=50"),
                ("builtin_interfaces/Time", "stamp"),
                ("uint8", "level"),
                ("string", "name"),
                ("string", "msg"),
                ("string", "file"),
                ("string", "function"),
                ("uint32", "line"),
            ]
        );
        assert_eq!(
            nested,
            "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
        );
        assert_eq!(CHANNELS[..7], topic::ALL);
        assert!(CHANNELS.iter().all(|c| for_topic(c).is_some()));
    }

    #[test]
    fn the_size_reader_sees_a_field_missing_from_a_schema() {
        let s = for_topic(topic::MEASUREMENT).unwrap();
        let fewer = s.text.replacen("float64 rate_dps\n", "", 1);
        assert_eq!(cdr_size(&s.text) - cdr_size(&fewer), 8);
    }
}
