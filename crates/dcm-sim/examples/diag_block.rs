//! Where does the task's motion go? Re-runs sweep trials with DCM and the oracle and counts
//! robot-steps after the warm-up: held (an end of a tree link the method does not certify,
//! h < 0 in a direction), blocked (certified, the task asks for motion, but |u| < |u_ref| / 2),
//! slowed (|u| in [1/2, 9/10) |u_ref|) and free; also the mean |u| / alpha. Args: team size,
//! trials... Env: as `dcm_sim::diag`.
fn main() -> anyhow::Result<()> {
    let a = dcm_sim::diag::numeric_args();
    let n = a[0];
    let env = dcm_sim::diag::env_from_vars()?;
    for m in [
        dcm_sim::run::RunMethod::DCM,
        dcm_sim::run::RunMethod::ORACLE,
    ] {
        let mut tot = [0usize; 4];
        let mut speed = 0.0;
        let mut prog = 0.0;
        for &t in &a[1..] {
            let s = dcm_sim::diag::scenario_from_vars()?;
            let s = dcm_sim::sweep::sweep_team(&env, &s, n, t)?;
            let warm = (s.task.warmup_s / s.dt).ceil() as usize;
            let alpha = s.control.alpha;
            let r = dcm_sim::run::run(&env, &s, m)?;
            let mut c = [0usize; 4];
            for rec in r.records.iter().skip(warm) {
                let mut held = vec![false; n];
                for (e, (hab, hba)) in rec.report.tree.iter().zip(&rec.report.tree_h) {
                    if hab.min(*hba) < 0.0 {
                        held[e.a] = true;
                        held[e.b] = true;
                    }
                }
                for ((ui, uri), &hi) in rec.u.iter().zip(&rec.u_ref).zip(&held) {
                    let (u, ur) = (ui.norm(), uri.norm());
                    speed += u / alpha;
                    let k = if hi {
                        0
                    } else if ur > 1e-3 && u < 0.5 * ur {
                        1
                    } else if ur > 1e-3 && u < 0.9 * ur {
                        2
                    } else {
                        3
                    };
                    c[k] += 1;
                }
            }
            let p = r.summary().progress();
            prog += p;
            let all: usize = c.iter().sum();
            println!(
                "{:?} trial {t}: progress {p:.2} held {:.2} blocked {:.2} slowed {:.2} free {:.2}",
                m.method,
                c[0] as f64 / all as f64,
                c[1] as f64 / all as f64,
                c[2] as f64 / all as f64,
                c[3] as f64 / all as f64
            );
            for (t, ck) in tot.iter_mut().zip(c) {
                *t += ck;
            }
        }
        let all: usize = tot.iter().sum();
        println!(
            "{:?} all: progress {:.3} held {:.3} blocked {:.3} slowed {:.3} free {:.3} mean |u|/alpha {:.3}",
            m.method,
            prog / (a.len() - 1) as f64,
            tot[0] as f64 / all as f64,
            tot[1] as f64 / all as f64,
            tot[2] as f64 / all as f64,
            tot[3] as f64 / all as f64,
            speed / all as f64
        );
    }
    Ok(())
}
