//! Helpers shared by the integration tests: a hand-built 3-robot setup, a GP snapshot built
//! from dcm-core's `OnlineGp`, robot states, readings.

#![allow(dead_code)]

use dcm_controller::{ControllerSetup, Method, Timing};
use dcm_core::Vec2;
use dcm_core::gp::{GpParams, OnlineGp};
use dcm_core::gp_dense::LocalParams;
use dcm_core::link::BarrierForm;
use dcm_core::policy::{MccstParams, MethodSpec, Planner, TaskParams};
use dcm_core::prior::PriorMean;
use dcm_core::step::ControlParams;
use dcm_core::unicycle::{DriveParams, Pose};
use dcm_msgs::{Header, MAX_GP_POINTS, ModelSnapshot, RobotState, RssiSample, robot_flags};

pub const EPS: f64 = -25.0;
pub const FORM: BarrierForm = BarrierForm::Lcb {
    beta: 1.0,
    margin: 2.0,
};

pub fn gp_params() -> GpParams {
    GpParams {
        sigma_f: 3.0,
        length: 0.4,
        noise_var: 6.0,
        budget: 300,
        merge_radius: 0.05,
        count_cap: 4,
        ..Default::default()
    }
}

/// Control points of the 3-robot team.
pub fn points() -> [Vec2; 3] {
    [
        Vec2::new(0.0, 0.0),
        Vec2::new(0.7, 0.0),
        Vec2::new(0.35, 0.6),
    ]
}

/// Headings of the 3 robots.
pub const HEADINGS: [f64; 3] = [0.3, 2.0, -1.2];

pub fn setup(method: Method) -> ControllerSetup {
    let mut control = ControlParams {
        r_obs: 0.28 + 0.1,
        ..ControlParams::default()
    };
    // Generous limits: the tests run unoptimised next to other builds; a timeout would make
    // the oracle comparison flaky (the deadline test sets its own).
    control.qp.time_limit = 2.0;
    ControllerSetup {
        ids: vec![0, 1, 2],
        spec: MethodSpec {
            method,
            planner: Planner::Deployed,
            control,
            task: TaskParams {
                gain: 1.0,
                warmup_s: 0.0,
                warmup_still: false,
            },
            mccst: MccstParams::default(),
            eps: EPS,
            barrier: FORM,
            prior: PriorMean::None,
            kernel: (3.0, 0.4),
            evaluation: LocalParams::default(),
            max_gp_points: MAX_GP_POINTS,
        },
        // Robots 0 and 1 are pulled apart, robot 2 upwards.
        goals: vec![
            Vec2::new(-2.0, -0.3),
            Vec2::new(2.5, 0.2),
            Vec2::new(0.4, 3.0),
        ],
        // One obstacle sphere near robot 1, far ones elsewhere.
        obstacles: vec![
            Vec2::new(1.2, 0.1),
            Vec2::new(5.0, 5.0),
            Vec2::new(-3.0, 4.0),
        ],
        drive: DriveParams::default(),
        timing: Timing {
            period_ns: 50_000_000,
            deadline_ns: 5_000_000_000,
            max_state_age_ns: 200_000_000,
            command_validity_ms: 250,
            command_latency_ns: 0,
            reading_max_age_ns: 1_000_000_000,
            reading_future_ns: 100_000_000,
        },
    }
}

/// [`setup`] for MCCST with range R_c and its tolerance.
pub fn setup_mccst(range: f64, tolerance: f64) -> ControllerSetup {
    let mut s = setup(Method::Mccst);
    s.spec.mccst = MccstParams { range, tolerance };
    s
}

/// A GP trained on strong links around the team's positions: label = 12 - 10 d dB above eps
/// (strong up to ~1.2 m), with a deterministic wobble.
pub fn trained_gp() -> OnlineGp {
    trained_gp_at(&points(), 12)
}

/// [`trained_gp`] around the positions `pts`, `per_pair` samples per directed pair.
pub fn trained_gp_at(pts: &[Vec2], per_pair: u32) -> OnlineGp {
    let mut gp = OnlineGp::new(gp_params(), 16).unwrap();
    let n = pts.len();
    let mut k = 0u32;
    for a in 0..n {
        for b in 0..n {
            if a == b {
                continue;
            }
            for s in 0..per_pair {
                let t = f64::from(s) * 0.52;
                let off_a = Vec2::new(0.15 * t.cos(), 0.15 * t.sin());
                let off_b = Vec2::new(0.12 * (1.3 * t).sin(), -0.12 * (0.7 * t).cos());
                let (xa, xb) = (pts[a] + off_a, pts[b] + off_b);
                let d = (xa - xb).norm();
                k += 1;
                let wobble = 0.5 * f64::from(k % 5) - 1.0;
                gp.add([xa.x, xa.y, xb.x, xb.y], 12.0 - 10.0 * d + wobble)
                    .unwrap();
            }
        }
    }
    gp.refresh();
    gp
}

/// The snapshot ingest would publish for `gp` (seq, stamp).
pub fn snapshot_of(gp: &mut OnlineGp, seq: u64, stamp_ns: u64) -> Box<ModelSnapshot> {
    let mut m = ModelSnapshot::boxed();
    fill_snapshot(&mut m, gp);
    m.header = Header::new(seq, stamp_ns);
    m
}

/// Writes `gp` into a fresh (initialised, empty) snapshot.
pub fn fill_snapshot(m: &mut ModelSnapshot, gp: &mut OnlineGp) {
    let mut packed = Vec::new();
    gp.export_packed(&mut packed);
    let alpha = gp.alpha().to_vec();
    m.sigma_f = gp.params().sigma_f;
    m.length = gp.params().length;
    m.eps = EPS;
    m.set_barrier(BarrierForm::Lcb {
        beta: 1.0,
        margin: 2.0,
    });
    m.samples_total = gp.len() as u64;
    for (i, x) in gp.inputs().iter().enumerate() {
        let row = &packed[i * (i + 1) / 2..i * (i + 1) / 2 + i + 1];
        m.push_point(*x, alpha[i], row).unwrap();
    }
}

/// The axle pose whose control point is `p` at heading `theta`.
pub fn axle_for(p: Vec2, theta: f64) -> Pose {
    let d = DriveParams::default().projection;
    Pose {
        pos: p - d * Vec2::new(theta.cos(), theta.sin()),
        theta,
    }
}

/// Fresh, alive states of the team at `points()` (in reverse order, to exercise the id
/// lookup).
pub fn states(stamp_ns: u64) -> Vec<RobotState> {
    let pts = points();
    (0..3u16)
        .rev()
        .map(|id| {
            let i = usize::from(id);
            let pose = axle_for(pts[i], HEADINGS[i]);
            RobotState {
                id,
                flags: robot_flags::ALIVE | robot_flags::ENABLED,
                telemetry_seq: 0,
                x: pose.pos.x,
                y: pose.pos.y,
                theta: pose.theta,
                v: 0.0,
                w: 0.0,
                stamp_ns,
            }
        })
        .collect()
}

/// Readings: 0 <-> 1 and 1 <-> 2 strong both ways, 0 <-> 2 strong one way only.
pub fn readings(stamp_ns: u64) -> Vec<RssiSample> {
    let s = |tx: u16, rx: u16, rssi_db: f32| RssiSample {
        tx,
        rx,
        rssi_db,
        stamp_ns,
    };
    vec![
        s(0, 1, -18.0),
        s(1, 0, -19.0),
        s(1, 2, -21.0),
        s(2, 1, -20.0),
        s(0, 2, -22.0),
        s(2, 0, -31.0),
    ]
}

/// The measured graph `readings()` gives (written out by hand).
pub fn measured_by_hand() -> Vec<bool> {
    vec![
        false, true, false, //
        true, false, true, //
        false, true, false,
    ]
}
