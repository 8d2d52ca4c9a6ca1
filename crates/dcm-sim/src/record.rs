//! A lockstep run as an MCAP recording ([`McapSink`], a [`StepSink`]): the team for the
//! Foxglove app (frames, poses, the scene with the tree coloured by h), the status (lambda_2
//! of the true graph, D_min, perturbation, step time, QP outcome), the tree, the readings,
//! log lines, and what a replay needs (the setup, each step's policy input and output, every
//! published snapshot, exactly).

use std::path::{Path, PathBuf};

use anyhow::Result;
use dcm_core::Vec2;
use dcm_core::gp_view::PackedGp;
use dcm_core::link::BarrierForm;
use dcm_record::foxglove::messages::log::Level;
use dcm_record::scene::{self, RobotPose};
use dcm_record::topics::{
    self, Input, Output, Reading, Readings, Setup, Status, Tree, TreeEdge, finite,
};
use dcm_record::{RecordOptions, Recorder, snapshot};
use dcm_world::scenario::Scenario;

use crate::run::{RunMethod, StepSink, StepView};

/// The default bound of one recording part (MiB); `--mcap-max-mb` changes it.
pub const DEFAULT_MAX_MB: u64 = 512;

/// Records a run (see the module docs).
pub struct McapSink {
    rec: Recorder,
    n: usize,
    eps: f64,
    warmup_ns: u64,
    lcb: Option<(f64, f64)>,
    theta: Vec<f64>,
    buf: Vec<u8>,
    held: bool,
    usable: bool,
}

/// The setup record of a run of `method` on `scenario` (its file's text, `toml`, with the
/// overrides applied to it).
pub fn setup_of(
    scenario: &Scenario,
    toml: Option<String>,
    steps: Option<usize>,
    truth: Option<String>,
    method: RunMethod,
    publish_hz: f64,
    obstacles: &[Vec2],
) -> Setup {
    Setup {
        source: "dcm-sim experiment".into(),
        scenario_name: scenario.name.clone(),
        scenario_toml: toml,
        steps,
        truth,
        method: method.label(),
        publish_hz,
        ids: (0..scenario.robots.len() as u16).collect(),
        obstacles: obstacles.iter().map(|o| [o.x, o.y]).collect(),
        site: None,
    }
}

/// The barrier form as the snapshot record stores it.
pub fn lcb_of(form: BarrierForm) -> Option<(f64, f64)> {
    match form {
        BarrierForm::Paper => None,
        BarrierForm::Lcb { beta, margin } => Some((beta, margin)),
    }
}

impl McapSink {
    /// Starts a recording at `path` (parts of at most `max_bytes` message bytes, 0: one file)
    /// with the setup record first.
    pub fn create(path: &Path, max_bytes: u64, scenario: &Scenario, setup: &Setup) -> Result<Self> {
        let mut rec = Recorder::new(Some(RecordOptions {
            path: path.to_path_buf(),
            max_bytes,
            compression: Default::default(),
        }))?;
        rec.json(topics::SETUP, 0, setup)?;
        rec.log_line(
            0,
            Level::Info,
            "dcm-sim",
            &format!(
                "{}: {} robots, method {}, {} steps of {} s",
                scenario.name,
                scenario.robots.len(),
                setup.method,
                scenario.steps,
                scenario.dt
            ),
        )?;
        Ok(Self {
            rec,
            n: scenario.robots.len(),
            eps: scenario.data.eps,
            warmup_ns: (scenario.task.warmup_s * 1e9).round() as u64,
            lcb: lcb_of(scenario.barrier),
            theta: vec![0.0; scenario.robots.len()],
            buf: vec![],
            held: false,
            usable: true,
        })
    }

    /// Finishes the file; returns the parts written.
    pub fn finish(self) -> Result<Vec<PathBuf>> {
        Ok(self.rec.close()?)
    }
}

fn xy(v: &Vec2) -> [f64; 2] {
    [v.x, v.y]
}

impl StepSink for McapSink {
    fn snapshot(&mut self, id: (u64, u64), gp: &PackedGp<'_>) -> Result<()> {
        snapshot::encode(
            id.0,
            id.1,
            self.lcb,
            gp.sigma_f,
            gp.length,
            gp.x,
            gp.alpha,
            gp.chol,
            &mut self.buf,
        );
        self.rec.raw(topics::MODEL, id.1, &self.buf)?;
        Ok(())
    }

    fn step(&mut self, v: &StepView<'_>) -> Result<()> {
        let t = v.now_ns;
        let r = v.record;
        let n = self.n;
        // Single integrators have no heading: show the direction of motion.
        for (th, u) in self.theta.iter_mut().zip(&r.u) {
            if u.norm() > 1e-6 {
                *th = u.y.atan2(u.x);
            }
        }
        let robots: Vec<RobotPose> =
            r.x.iter()
                .zip(&self.theta)
                .enumerate()
                .map(|(k, (p, &theta))| RobotPose {
                    id: k as u16,
                    x: p.x,
                    y: p.y,
                    theta,
                })
                .collect();
        self.rec.tf(t, &scene::frame_transforms(t, &robots))?;
        self.rec.robots(t, &scene::poses(t, &robots))?;
        let edges: Vec<TreeEdge> = r
            .report
            .tree
            .iter()
            .zip(&r.report.tree_h)
            .map(|(e, &(hab, hba))| TreeEdge {
                a: e.a as u16,
                b: e.b as u16,
                h_ab: finite(hab),
                h_ba: finite(hba),
            })
            .collect();
        let mut measured = vec![];
        for i in 0..n {
            for j in i + 1..n {
                if v.readings[i * n + j] >= self.eps && v.readings[j * n + i] >= self.eps {
                    measured.push((i as u16, j as u16));
                }
            }
        }
        let goals: Vec<(u16, [f64; 2])> = v
            .goals
            .iter()
            .enumerate()
            .map(|(k, g)| (k as u16, xy(g)))
            .collect();
        self.rec
            .scene(t, &scene::scene(t, &robots, &edges, &measured, &goals))?;
        let times = &r.report.times;
        let outcome = r.report.outcome.map_or("none", |o| o.name());
        self.rec.json(
            topics::STATUS,
            t,
            &Status {
                t_ns: t,
                tick: r.step as u64,
                outcome: outcome.into(),
                lambda2: finite(r.lambda2_smooth),
                d_min: finite(r.d_min_robots.min(r.d_min_obstacles)),
                perturbation: finite(r.perturbation),
                tick_us: (times.links + times.tree + times.qp + r.t_gp) * 1e6,
                slack: finite(r.report.slack),
                min_tree_h: finite(r.report.min_tree_h),
                gp_size: r.gp_size as u64,
                model_seq: v.model.map_or(0, |m| m.0),
                warming_up: t < self.warmup_ns,
                task_held: r.report.task_held,
                states_seq: 0,
                rssi_seq: 0,
                rssi_batches: 0,
                clock_stop: None,
            },
        )?;
        self.rec.json(topics::TREE, t, &Tree { t_ns: t, edges })?;
        let mut samples = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                let rssi = v.readings[i * n + j];
                if i != j && rssi.is_finite() {
                    samples.push(Reading {
                        tx: i as u16,
                        rx: j as u16,
                        rssi_db: rssi,
                        stamp_ns: t,
                    });
                }
            }
        }
        self.rec.json(
            topics::READINGS,
            t,
            &Readings {
                t_ns: t,
                seq: 0,
                samples,
            },
        )?;
        self.rec.json(
            topics::INPUT,
            t,
            &Input {
                t_ns: t,
                x: r.x.iter().map(xy).collect(),
                goals: v.goals.iter().map(xy).collect(),
                readings: v.readings.iter().map(|&x| finite(x)).collect(),
                model: v.model.map(|(a, b)| [a, b]),
            },
        )?;
        self.rec.json(
            topics::OUTPUT,
            t,
            &Output {
                t_ns: t,
                u_ref: r.u_ref.iter().map(xy).collect(),
                u: r.u.iter().map(xy).collect(),
            },
        )?;
        // Log lines on changes.
        let usable = r.report.outcome.is_some_and(|o| o.is_usable());
        if usable != self.usable {
            let (level, msg) = if usable {
                (
                    Level::Info,
                    format!("step {}: the QP is usable again", r.step),
                )
            } else {
                (
                    Level::Warning,
                    format!("step {}: QP {outcome}, the team stops", r.step),
                )
            };
            self.rec.log_line(t, level, "dcm-sim", &msg)?;
            self.usable = usable;
        }
        if r.report.task_held != self.held {
            let msg = if r.report.task_held {
                format!(
                    "step {}: task held, a tree link is not certified (min h {:.2} dB)",
                    r.step, r.report.min_tree_h
                )
            } else {
                format!("step {}: every tree link certified, task resumed", r.step)
            };
            self.rec.log_line(t, Level::Info, "dcm-sim", &msg)?;
            self.held = r.report.task_held;
        }
        if r.lambda2_smooth <= 0.0 {
            self.rec.log_line(
                t,
                Level::Error,
                "dcm-sim",
                &format!("step {}: the true graph is disconnected", r.step),
            )?;
        }
        Ok(())
    }
}
