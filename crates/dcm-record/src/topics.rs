//! The topics of a recording and the messages of our own topics.
//!
//! Well-known Foxglove schemas (protobuf) where one fits: [`TF`] (`foxglove.FrameTransforms`),
//! [`ROBOTS`] (`foxglove.PosesInFrame`), [`SCENE`] (`foxglove.SceneUpdate`: robots, the
//! measured links and the tree coloured by h, the task places) and [`LOG`] (`foxglove.Log`).
//! Our own topics are JSON with a JSON schema (Foxglove plots their fields), except the model
//! snapshot, a binary blob ([`crate::snapshot`]). Every `f64` of a JSON message is printed in
//! its shortest round-trip form and parsed back exactly (serde_json's `float_roundtrip`), so a
//! replay reads the values the run used, bit for bit; a non-finite value is `null`.

use serde::{Deserialize, Serialize};

/// `foxglove.FrameTransforms`: `world` -> `robot_<id>` (the axle pose; the sim's
/// single-integrator positions with the heading of their motion).
pub const TF: &str = "/tf";
/// `foxglove.PosesInFrame`: every robot's pose in `world`.
pub const ROBOTS: &str = "/robots";
/// `foxglove.SceneUpdate`: robots, links, tree, task places.
pub const SCENE: &str = "/scene";
/// `foxglove.Log`: log lines.
pub const LOG: &str = "/log";
/// `foxglove.Grid`: the learned map around one robot (dcm-monitor: `r_mean` and `h`, dB).
pub const MAP: &str = "/dcm/map";
/// [`Status`]: lambda_2, D_min, perturbation, tick time, QP outcome.
pub const STATUS: &str = "/dcm/status";
/// [`Tree`]: the maintained tree with h per direction.
pub const TREE: &str = "/dcm/tree";
/// [`Readings`]: RSSI readings.
pub const READINGS: &str = "/dcm/readings";
/// [`Setup`]: what a replay needs to rebuild the policy (once, first).
pub const SETUP: &str = "/dcm/setup";
/// [`Input`]: one step's policy input (the simulator's lockstep runs).
pub const INPUT: &str = "/dcm/input";
/// [`Output`]: one step's u_ref and u (the simulator's lockstep runs).
pub const OUTPUT: &str = "/dcm/output";
/// The model snapshot ([`crate::snapshot`], binary), once per new snapshot.
pub const MODEL: &str = "/dcm/model";
/// [`Commands`]: the controller's wheel commands (daemons).
pub const COMMANDS: &str = "/dcm/commands";
/// [`States`]: the bridge's robot states (daemons).
pub const STATES: &str = "/dcm/states";
/// [`Tasks`]: task places (daemons: when they change).
pub const TASKS: &str = "/dcm/tasks";

/// The message encoding of [`MODEL`].
pub const MODEL_ENCODING: &str = "dcm-gp-snapshot-v1";

/// `null` for a value that is not finite (JSON has no NaN or infinity).
pub fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// The controller's status of one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Step time (ns; the simulator's time, or the controller's `CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// Step or tick index.
    pub tick: u64,
    /// The step's outcome (`solved`, `recovered`, `fallback_stop`, `no_input`, ...).
    pub outcome: String,
    /// lambda_2 of the TRUE graph (simulator) or of the measured graph (daemons; both
    /// readings >= eps), `null` when unknown.
    pub lambda2: Option<f64>,
    /// Smallest robot-robot distance (m).
    pub d_min: Option<f64>,
    /// (1/N) sum ||u_i - u_ref_i||^2, when known.
    pub perturbation: Option<f64>,
    /// Time of the step's work (us).
    pub tick_us: f64,
    /// Recovery slack.
    pub slack: Option<f64>,
    /// Smallest h over the tree's links (dB; < 0: a link not certified).
    pub min_tree_h: Option<f64>,
    /// GP points of the model used.
    pub gp_size: u64,
    /// `seq` of the model snapshot used (0: none).
    pub model_seq: u64,
    /// The warm-up held the task.
    pub warming_up: bool,
    /// The task was held for an uncertified tree link.
    pub task_held: bool,
    /// `seq` of the robot states the controller's tick used (daemons; 0: none or the
    /// simulator).
    #[serde(default)]
    pub states_seq: u64,
    /// `seq` of the newest RSSI batch the tick had drained (daemons; 0: none or the
    /// simulator): with `rssi_batches`, the readings input a replay feeds the tick.
    #[serde(default)]
    pub rssi_seq: u64,
    /// RSSI batches the controller had drained since start, up to this tick (daemons).
    #[serde(default)]
    pub rssi_batches: u64,
    /// The tick was stopped by a clock: its work overran the deadline, or its QP its time
    /// limit (daemons; `"deadline"`, `"qp_time_limit"`). A replay, which does not run in real
    /// time, stops those ticks as the controller did.
    #[serde(default)]
    pub clock_stop: Option<String>,
}

/// [`Status::clock_stop`] of a tick whose work overran its deadline.
pub const CLOCK_STOP_DEADLINE: &str = "deadline";
/// [`Status::clock_stop`] of a tick whose QP stopped at its time limit.
pub const CLOCK_STOP_QP_TIME_LIMIT: &str = "qp_time_limit";

impl Status {
    /// The [`Status::clock_stop`] of a controller status with these `status_flags`.
    pub fn clock_stop_of(flags: u32) -> Option<String> {
        use dcm_msgs::status_flags::{DEADLINE_OVERRUN, QP_TIME_LIMIT};
        if flags & DEADLINE_OVERRUN != 0 {
            Some(CLOCK_STOP_DEADLINE.into())
        } else if flags & QP_TIME_LIMIT != 0 {
            Some(CLOCK_STOP_QP_TIME_LIMIT.into())
        } else {
            None
        }
    }
}

/// One tree link with its barrier values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TreeEdge {
    /// Robot id of one end.
    pub a: u16,
    /// Robot id of the other end.
    pub b: u16,
    /// h of a -> b (dB), when known.
    pub h_ab: Option<f64>,
    /// h of b -> a (dB), when known.
    pub h_ba: Option<f64>,
}

/// The maintained tree.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tree {
    /// Step time (ns).
    pub t_ns: u64,
    /// Edges.
    pub edges: Vec<TreeEdge>,
}

/// One RSSI reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reading {
    /// Transmitter id.
    pub tx: u16,
    /// Receiver id.
    pub rx: u16,
    /// dB.
    pub rssi_db: f64,
    /// When it was measured (ns).
    pub stamp_ns: u64,
}

/// A batch of readings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Readings {
    /// Step time or receive time (ns).
    pub t_ns: u64,
    /// The `RssiBatch`'s `header.seq` (daemons; 0: the simulator).
    #[serde(default)]
    pub seq: u64,
    /// The readings.
    pub samples: Vec<Reading>,
}

impl Readings {
    /// The record of one `RssiBatch` message: its sequence number, stamp and samples (an
    /// error when its sample count is out of range).
    pub fn of_batch(m: &dcm_msgs::RssiBatch) -> Result<Self, dcm_msgs::MsgError> {
        use dcm_msgs::Message;
        let samples = m.as_slice()?;
        Ok(Self {
            t_ns: m.header().stamp_ns,
            seq: m.header().seq,
            samples: samples
                .iter()
                .map(|s| Reading {
                    tx: s.tx,
                    rx: s.rx,
                    rssi_db: f64::from(s.rssi_db),
                    stamp_ns: s.stamp_ns,
                })
                .collect(),
        })
    }
}

/// What a replay needs besides the per-step inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Setup {
    /// Who wrote the recording (`dcm-sim experiment`, `dcm-monitor`).
    pub source: String,
    /// The scenario's name.
    pub scenario_name: String,
    /// The scenario file's text, when the writer had it.
    pub scenario_toml: Option<String>,
    /// A step-count override applied to it.
    pub steps: Option<usize>,
    /// A truth override applied to it (`smooth`, `nearest`).
    pub truth: Option<String>,
    /// The method's label (`dcm`, `dcm-exact`, `mccst-0.7`, ...).
    pub method: String,
    /// Model snapshots per second.
    pub publish_hz: f64,
    /// Robot ids, team order.
    pub ids: Vec<u16>,
    /// The obstacle spheres' centres the policy was built with (m).
    pub obstacles: Vec<[f64; 2]>,
    /// The site file (daemons).
    pub site: Option<String>,
}

/// One step's policy input (the simulator's lockstep runs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Input {
    /// Step time (ns).
    pub t_ns: u64,
    /// Control points (m), team order.
    pub x: Vec<[f64; 2]>,
    /// Task places (m).
    pub goals: Vec<[f64; 2]>,
    /// `readings[i * n + j]`: i -> j (dB; `null`: none).
    pub readings: Vec<Option<f64>>,
    /// Identity `(seq, stamp_ns)` of the snapshot the step used (`null`: none).
    pub model: Option<[u64; 2]>,
}

/// One step's output (the simulator's lockstep runs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Output {
    /// Step time (ns).
    pub t_ns: u64,
    /// Nominal velocities.
    pub u_ref: Vec<[f64; 2]>,
    /// Applied velocities (the commands of the lockstep simulator).
    pub u: Vec<[f64; 2]>,
}

/// One wheel command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Robot id.
    pub id: u16,
    /// Left wheel (speed units).
    pub left: i32,
    /// Right wheel.
    pub right: i32,
    /// Flags.
    pub flags: u16,
}

/// The controller's wheel commands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Commands {
    /// Publish time (ns).
    pub t_ns: u64,
    /// Message sequence number.
    pub seq: u64,
    /// `normal`, `fallback_stop`, `shutdown_stop`.
    pub mode: String,
    /// Commands.
    pub commands: Vec<Command>,
}

/// One robot state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// Robot id.
    pub id: u16,
    /// Flags.
    pub flags: u16,
    /// Axle pose x (m).
    pub x: f64,
    /// Axle pose y (m).
    pub y: f64,
    /// Heading (rad).
    pub theta: f64,
    /// Forward speed (m/s).
    pub v: f64,
    /// Turn rate (rad/s).
    pub w: f64,
    /// Measurement time (ns).
    pub stamp_ns: u64,
}

impl From<&dcm_msgs::RobotState> for State {
    fn from(r: &dcm_msgs::RobotState) -> Self {
        Self {
            id: r.id,
            flags: r.flags,
            x: r.x,
            y: r.y,
            theta: r.theta,
            v: r.v,
            w: r.w,
            stamp_ns: r.stamp_ns,
        }
    }
}

impl From<&State> for dcm_msgs::RobotState {
    fn from(r: &State) -> Self {
        // The record keeps no Telemetry sequence number: a replayed state has none.
        Self {
            id: r.id,
            flags: r.flags & !dcm_msgs::robot_flags::TELEMETRY_SEQ,
            telemetry_seq: 0,
            x: r.x,
            y: r.y,
            theta: r.theta,
            v: r.v,
            w: r.w,
            stamp_ns: r.stamp_ns,
        }
    }
}

impl States {
    /// The record of one `RobotStates` message: its stamp, seq and robots.
    pub fn from_robots(t_ns: u64, seq: u64, robots: &[dcm_msgs::RobotState]) -> Self {
        Self {
            t_ns,
            seq,
            robots: robots.iter().map(State::from).collect(),
        }
    }
}

/// The bridge's robot states.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct States {
    /// Publish time (ns).
    pub t_ns: u64,
    /// Message sequence number.
    pub seq: u64,
    /// Robots.
    pub robots: Vec<State>,
}

/// Task places.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tasks {
    /// Publish time (ns).
    pub t_ns: u64,
    /// Places (m), team order.
    pub places: Vec<[f64; 2]>,
}

/// The JSON schema of a topic's messages (Foxglove uses it to offer the fields in plots).
pub fn json_schema(topic: &str) -> &'static str {
    match topic {
        STATUS => {
            r#"{"type":"object","properties":{"t_ns":{"type":"integer"},"tick":{"type":"integer"},"outcome":{"type":"string"},"lambda2":{"type":["number","null"]},"d_min":{"type":["number","null"]},"perturbation":{"type":["number","null"]},"tick_us":{"type":"number"},"slack":{"type":["number","null"]},"min_tree_h":{"type":["number","null"]},"gp_size":{"type":"integer"},"model_seq":{"type":"integer"},"warming_up":{"type":"boolean"},"task_held":{"type":"boolean"},"states_seq":{"type":"integer"},"rssi_seq":{"type":"integer"},"rssi_batches":{"type":"integer"},"clock_stop":{"type":["string","null"]}}}"#
        }
        TREE => {
            r#"{"type":"object","properties":{"t_ns":{"type":"integer"},"edges":{"type":"array","items":{"type":"object","properties":{"a":{"type":"integer"},"b":{"type":"integer"},"h_ab":{"type":["number","null"]},"h_ba":{"type":["number","null"]}}}}}}"#
        }
        READINGS => {
            r#"{"type":"object","properties":{"t_ns":{"type":"integer"},"seq":{"type":"integer"},"samples":{"type":"array","items":{"type":"object","properties":{"tx":{"type":"integer"},"rx":{"type":"integer"},"rssi_db":{"type":"number"},"stamp_ns":{"type":"integer"}}}}}}"#
        }
        _ => r#"{"type":"object"}"#,
    }
}

/// The schema name of a JSON topic.
pub fn schema_name(topic: &str) -> &'static str {
    match topic {
        STATUS => "dcm.Status",
        TREE => "dcm.Tree",
        READINGS => "dcm.Readings",
        SETUP => "dcm.Setup",
        INPUT => "dcm.Input",
        OUTPUT => "dcm.Output",
        COMMANDS => "dcm.Commands",
        STATES => "dcm.States",
        TASKS => "dcm.Tasks",
        _ => "dcm.Unknown",
    }
}

/// Every JSON topic.
pub const JSON_TOPICS: [&str; 9] = [
    STATUS, TREE, READINGS, SETUP, INPUT, OUTPUT, COMMANDS, STATES, TASKS,
];
