//! Replay of a `dcm-sim experiment` recording: the recorded setup rebuilds the policy (the
//! controller's step, [`dcm_core::policy::Policy`]); each recorded step's input (positions,
//! readings, goals, the snapshot it used, from the recording's exact snapshot records) goes
//! through it again, and the controls it computes are compared with the recorded ones.
//! Lockstep runs have no timing in their inputs: the replay is bit-identical.

use anyhow::{Context, Result, bail};
use dcm_core::Vec2;
use dcm_core::gp_view::PackedGpBuf;
use dcm_core::link::BarrierForm;
use dcm_core::policy::{Method, ModelInput, Planner, PolicyInput, Snapshot};
use dcm_record::reader::Recording;
use dcm_record::snapshot;
use dcm_record::topics::{self, Input, Output, Setup};
use dcm_world::scenario::Scenario;

use crate::run::{RunMethod, policy_with};

/// What the replay found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayReport {
    /// The recorded method.
    pub method: String,
    /// Steps replayed.
    pub steps: usize,
    /// Snapshot records loaded.
    pub snapshots: usize,
    /// Steps whose recomputed u differs from the recorded u in any bit.
    pub mismatched_steps: usize,
    /// The first such step.
    pub first_mismatch: Option<usize>,
    /// The largest |u_replayed - u_recorded| over every robot and component (m/s).
    pub max_abs_diff: f64,
    /// The same for u_ref.
    pub max_abs_diff_u_ref: f64,
}

/// How to replay.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReplayOptions {
    /// Ignore the recorded snapshots (the policy runs on the prior only): a negative control,
    /// the commands must then differ.
    pub drop_models: bool,
}

fn vecs(v: &[[f64; 2]]) -> Vec<Vec2> {
    v.iter().map(|p| Vec2::new(p[0], p[1])).collect()
}

/// The recorded setup's scenario, with its overrides.
pub fn scenario_of(setup: &Setup) -> Result<Scenario> {
    let text = setup
        .scenario_toml
        .as_deref()
        .context("the recording's setup has no scenario text")?;
    let mut s = Scenario::parse(&setup.scenario_name, text)?;
    if let Some(k) = setup.steps {
        s.steps = k;
    }
    if let Some(t) = &setup.truth {
        s.truth = match t.as_str() {
            "smooth" => dcm_world::TruthKind::Smooth,
            "nearest" => dcm_world::TruthKind::Nearest,
            o => bail!("unknown truth `{o}` in the recording's setup"),
        };
    }
    Ok(s)
}

/// Replays `rec` (see the module docs).
pub fn replay(rec: &Recording, opts: ReplayOptions) -> Result<ReplayReport> {
    let setup: Setup = rec
        .topic(topics::SETUP)
        .next()
        .context("the recording has no /dcm/setup message (is it the first part of a dcm-sim recording?)")?
        .json()?;
    let scenario = scenario_of(&setup)?;
    let method = RunMethod::parse(&setup.method)
        .with_context(|| format!("unknown method `{}` in the recording", setup.method))?;
    match (method.method, method.planner) {
        (Method::Oracle, _) => {
            bail!("an oracle run reads the world's truth: not replayable from a recording")
        }
        (Method::Dcm, Planner::Exact) => {
            bail!(
                "a dcm-exact run evaluates the learner's online GP: not replayable from snapshots"
            )
        }
        (Method::Mccst, _) if method.range == 0.0 => {
            bail!("an mccst-safe run is a search over discs; replay the disc it chose")
        }
        _ => {}
    }
    let n = scenario.robots.len();
    if setup.ids.len() != n {
        bail!(
            "the setup names {} robots, its scenario {}",
            setup.ids.len(),
            n
        );
    }
    let mut policy = policy_with(&scenario, method, vecs(&setup.obstacles));
    let mut gp = PackedGpBuf::default();
    let mut gp_id = None;
    let mut form = scenario.barrier;
    let mut report = ReplayReport {
        method: setup.method.clone(),
        ..ReplayReport::default()
    };
    let mut pending: Option<Input> = None;
    let mut readings = vec![f64::NAN; n * n];
    let mut u_ref = vec![Vec2::zeros(); n];
    let mut u = vec![Vec2::zeros(); n];
    for m in &rec.messages {
        match m.topic.as_str() {
            topics::MODEL if !opts.drop_models => {
                let s = snapshot::decode(&m.data)?;
                gp.x = s.x;
                gp.alpha = s.alpha;
                gp.chol = s.chol;
                gp.sigma_f = s.sigma_f;
                gp.length = s.length;
                form = match s.lcb {
                    None => BarrierForm::Paper,
                    Some((beta, margin)) => BarrierForm::Lcb { beta, margin },
                };
                gp_id = Some((s.seq, s.stamp_ns));
                report.snapshots += 1;
            }
            topics::INPUT => pending = Some(m.json()?),
            topics::OUTPUT => {
                let out: Output = m.json()?;
                let Some(input) = pending.take() else {
                    bail!("an output at {} ns without its input", m.log_time);
                };
                if input.t_ns != out.t_ns {
                    bail!("input at {} ns, output at {} ns", input.t_ns, out.t_ns);
                }
                if input.x.len() != n || input.goals.len() != n || input.readings.len() != n * n {
                    bail!("the step at {} ns is not for {n} robots", input.t_ns);
                }
                for (r, v) in readings.iter_mut().zip(&input.readings) {
                    *r = v.unwrap_or(f64::NAN);
                }
                let x = vecs(&input.x);
                let goals = vecs(&input.goals);
                let model: ModelInput<'_> = match input.model {
                    Some(id) if !opts.drop_models => {
                        let id = (id[0], id[1]);
                        if gp_id != Some(id) {
                            bail!(
                                "the step at {} ns used snapshot {:?}, the recording holds {:?} (a part rotated away?)",
                                input.t_ns,
                                id,
                                gp_id
                            );
                        }
                        ModelInput::Snapshot(Snapshot {
                            gp: gp.view(),
                            form,
                            id,
                        })
                    }
                    _ => ModelInput::None,
                };
                policy.step(
                    &PolicyInput {
                        now_ns: input.t_ns,
                        x: &x,
                        readings: &readings,
                        goals: &goals,
                    },
                    model,
                    &mut u_ref,
                    &mut u,
                );
                if out.u.len() != n || out.u_ref.len() != n {
                    bail!("the output at {} ns is not for {n} robots", out.t_ns);
                }
                let mut same = true;
                for (a, b) in u.iter().zip(&out.u) {
                    for (p, q) in [(a.x, b[0]), (a.y, b[1])] {
                        same &= p.to_bits() == q.to_bits();
                        report.max_abs_diff = report.max_abs_diff.max((p - q).abs());
                    }
                }
                for (a, b) in u_ref.iter().zip(&out.u_ref) {
                    for (p, q) in [(a.x, b[0]), (a.y, b[1])] {
                        same &= p.to_bits() == q.to_bits();
                        report.max_abs_diff_u_ref = report.max_abs_diff_u_ref.max((p - q).abs());
                    }
                }
                if !same {
                    report.mismatched_steps += 1;
                    report.first_mismatch.get_or_insert(report.steps);
                }
                report.steps += 1;
            }
            _ => {}
        }
    }
    if report.steps == 0 {
        bail!("the recording holds no steps to replay (no /dcm/input and /dcm/output)");
    }
    Ok(report)
}
