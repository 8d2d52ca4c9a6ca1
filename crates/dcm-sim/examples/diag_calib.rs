//! How well calibrated is the model where the barrier binds? Re-runs sweep trials with DCM
//! and, at every step, evaluates the exact posterior of the snapshot the step used at each
//! tree link (both directions), against the run's truth: z = (truth - mu) / sigma, binned by
//! sigma. Also the held-out reading's error e = r - mu (the reading taken at that step, not
//! yet in the snapshot). Args: team size, trials... Env: as `dcm_sim::diag`.
use dcm_core::gp::{GpInput, Posterior};
use dcm_core::gp_dense::DenseGp;
use dcm_sim::run::{StepSink, StepView};

const BINS: [f64; 5] = [0.0, 0.5, 1.0, 2.0, f64::INFINITY];

#[derive(Default, Clone)]
struct Bin {
    n: usize,
    sz: f64,
    szz: f64,
    below1: usize,
    below2: usize,
    see: f64,
    sett: f64,
    svar: f64,
}

impl Bin {
    /// Adds another bin's sums.
    fn add(&mut self, o: &Bin) {
        self.n += o.n;
        self.sz += o.sz;
        self.szz += o.szz;
        self.below1 += o.below1;
        self.below2 += o.below2;
        self.see += o.see;
        self.sett += o.sett;
        self.svar += o.svar;
    }
}

struct Calib<'a> {
    gp: DenseGp,
    loaded: bool,
    stamp: u64,
    truth: &'a dyn dcm_world::RssiField,
    eps: f64,
    n: usize,
    bins: Vec<Bin>,
    scale: (f64, usize),
}

impl StepSink for Calib<'_> {
    fn snapshot(
        &mut self,
        id: (u64, u64),
        gp: &dcm_core::gp_view::PackedGp<'_>,
    ) -> anyhow::Result<()> {
        self.gp.load(gp)?;
        // The marginal likelihood's variance scale: y^T (K + S)^-1 y / Q.
        let q = gp.alpha.len();
        if q > 50 {
            let c: f64 = self
                .gp
                .labels()
                .iter()
                .zip(gp.alpha)
                .map(|(y, a)| y * a)
                .sum();
            self.scale.0 += c / q as f64;
            self.scale.1 += 1;
        }
        self.loaded = true;
        self.stamp = id.1;
        Ok(())
    }
    fn step(&mut self, v: &StepView<'_>) -> anyhow::Result<()> {
        if !self.loaded || self.stamp == v.now_ns {
            return Ok(());
        }
        let rec = v.record;
        let mut q: Vec<GpInput> = vec![];
        let mut who = vec![];
        for e in &rec.report.tree {
            for (a, b) in [(e.a, e.b), (e.b, e.a)] {
                let (xa, xb) = (rec.x[a], rec.x[b]);
                q.push([xa.x, xa.y, xb.x, xb.y]);
                who.push((a, b));
            }
        }
        let mut out = vec![Posterior::default(); q.len()];
        for (qc, oc) in q.chunks(16).zip(out.chunks_mut(16)) {
            self.gp.exact(qc, oc);
        }
        for (p, (a, b)) in out.iter().zip(who) {
            let s = p.var.max(1e-12).sqrt();
            // The GP's labels are R - eps (the data rule).
            let t = self.truth.rssi(rec.x[a], rec.x[b]) - self.eps;
            // Only links near the barrier: truth within 3 dB of eps.
            if t > 3.0 {
                continue;
            }
            let z = (t - p.mean) / s;
            let r = v.readings[a * self.n + b] - self.eps;
            let k = BINS
                .windows(2)
                .position(|w| s >= w[0] && s < w[1])
                .unwrap_or(0);
            let bin = &mut self.bins[k];
            bin.n += 1;
            bin.sz += z;
            bin.szz += z * z;
            bin.below1 += (z < -1.0) as usize;
            bin.below2 += (z < -2.0) as usize;
            if r.is_finite() {
                bin.see += (r - p.mean).powi(2);
                bin.sett += (t - p.mean).powi(2);
                bin.svar += p.var;
            }
        }
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    let a = dcm_sim::diag::numeric_args();
    let n = a[0];
    let env = dcm_sim::diag::env_from_vars()?;
    let mut total = vec![Bin::default(); BINS.len() - 1];
    for &t in &a[1..] {
        let s = dcm_sim::diag::scenario_from_vars()?;
        let s = dcm_sim::sweep::sweep_team(&env, &s, n, t)?;
        let truth = dcm_sim::run::truth_of(&env, &s);
        let mut sink = Calib {
            gp: DenseGp::new(s.gp.budget, 16),
            loaded: false,
            stamp: 0,
            truth,
            eps: s.data.eps,
            n,
            bins: vec![Bin::default(); BINS.len() - 1],
            scale: (0.0, 0),
        };
        let r = dcm_sim::diag::run_dcm(&env, &s, &mut sink)?;
        let lost = r
            .records
            .iter()
            .filter(|r| r.lambda2_smooth <= 1e-9)
            .count();
        let prog = r.summary().progress();
        let c = sink.scale.0 / sink.scale.1.max(1) as f64;
        print!("trial {t}: progress {prog:.2} lost steps {lost} ML scale {c:.3} |");
        for (k, b) in sink.bins.iter().enumerate() {
            if b.n > 0 {
                print!(
                    " s<{:.1}: n {} z {:+.2} rms {:.2}",
                    BINS[k + 1],
                    b.n,
                    b.sz / b.n as f64,
                    (b.szz / b.n as f64).sqrt()
                );
            }
            total[k].add(b);
        }
        println!();
    }
    println!("all trials, by sigma of the link's posterior (links within 3 dB of eps):");
    for (k, b) in total.iter().enumerate() {
        if b.n == 0 {
            continue;
        }
        let nf = b.n as f64;
        println!(
            "  sigma in [{:.1}, {:.1}): n {:6}  mean z {:+.2}  rms z {:.2}  P(z<-1) {:.3}  P(z<-2) {:.4}  | mean var {:.2}  E(t-mu)^2 {:.2}  E(r-mu)^2 {:.2}",
            BINS[k],
            BINS[k + 1],
            b.n,
            b.sz / nf,
            (b.szz / nf).sqrt(),
            b.below1 as f64 / nf,
            b.below2 as f64 / nf,
            b.svar / nf,
            b.sett / nf,
            b.see / nf
        );
    }
    Ok(())
}
