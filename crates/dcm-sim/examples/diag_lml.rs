//! Which kernel length scale do a run's own data prefer? Re-runs sweep trials with DCM and, at
//! every 10th published snapshot with at least 200 points, profiles the log marginal
//! likelihood of the snapshot's data (inputs, labels and each point's own noise, all recovered
//! from the packed factor) over a grid of length scales and noise-to-signal ratios, the
//! variance scale c in closed form. Prints the preferred length scale per trial and a summed
//! profile. Args: team size, trials... Env: as `dcm_sim::diag`.
use dcm_core::gp_dense::DenseGp;
use dcm_sim::run::{StepSink, StepView};
use faer::{Mat, Side};

const LENGTHS: [f64; 8] = [0.1, 0.15, 0.2, 0.25, 0.35, 0.5, 0.7, 1.0];
const RATIOS: [f64; 4] = [0.03, 0.1, 0.24, 0.6];

struct Lml {
    gp: DenseGp,
    every: usize,
    seen: usize,
    /// Sum over snapshots of the profile LML per point, [length][ratio].
    sum: Vec<[f64; RATIOS.len()]>,
    /// Sum over snapshots of the closed-form scale c, [length][ratio].
    csum: Vec<[f64; RATIOS.len()]>,
    snaps: usize,
}

/// Profile LML per point of (x, y) with kernel exp(-d^2 / 2 l^2) and noise ratio * s_i,
/// the scale c maximised: -1/2 (1 + ln 2 pi c) - ln|K0| / 2Q.
fn profile(x: &[[f64; 4]], y: &[f64], s: &[f64], l: f64, ratio: f64) -> (f64, f64) {
    let n = x.len();
    let il2 = 1.0 / (l * l);
    let k = Mat::<f64>::from_fn(n, n, |i, j| {
        let d2: f64 = (0..4).map(|d| (x[i][d] - x[j][d]).powi(2)).sum();
        (-0.5 * d2 * il2).exp() + if i == j { ratio * s[i] } else { 0.0 }
    });
    let Ok(llt) = k.llt(Side::Lower) else {
        return (f64::NEG_INFINITY, 0.0);
    };
    let lm = llt.L();
    let logdet: f64 = (0..n).map(|i| 2.0 * lm[(i, i)].ln()).sum();
    let ym = Mat::<f64>::from_fn(n, 1, |i, _| y[i]);
    let a = faer::linalg::solvers::Solve::solve(&llt, &ym);
    let quad: f64 = (0..n).map(|i| y[i] * a[(i, 0)]).sum();
    let c = quad / n as f64;
    let nf = n as f64;
    (
        -0.5 * (1.0 + (2.0 * std::f64::consts::PI * c).ln()) - 0.5 * logdet / nf,
        c,
    )
}

impl StepSink for Lml {
    fn snapshot(
        &mut self,
        _id: (u64, u64),
        gp: &dcm_core::gp_view::PackedGp<'_>,
    ) -> anyhow::Result<()> {
        let q = gp.x.len();
        if q < 200 {
            return Ok(());
        }
        self.seen += 1;
        if !self.seen.is_multiple_of(self.every) {
            return Ok(());
        }
        // The labels and each point's noise, recovered from the packed factor.
        self.gp.load(gp)?;
        let sf2 = gp.sigma_f * gp.sigma_f;
        // Each point's noise in units of sigma_f^2 (the shipped ratio is noise_var / sf2 / count).
        let s: Vec<f64> = self.gp.noise().iter().map(|v| v / sf2 / 0.24).collect();
        for (li, &l) in LENGTHS.iter().enumerate() {
            for (ri, &r) in RATIOS.iter().enumerate() {
                let (v, c) = profile(gp.x, self.gp.labels(), &s, l, r);
                self.sum[li][ri] += v;
                self.csum[li][ri] += c;
            }
        }
        self.snaps += 1;
        Ok(())
    }
    fn step(&mut self, _v: &StepView<'_>) -> anyhow::Result<()> {
        Ok(())
    }
}

fn best(sum: &[[f64; RATIOS.len()]]) -> (f64, f64) {
    let mut b = (f64::NEG_INFINITY, 0.0, 0.0);
    for (li, row) in sum.iter().enumerate() {
        for (ri, v) in row.iter().enumerate() {
            if *v > b.0 {
                b = (*v, LENGTHS[li], RATIOS[ri]);
            }
        }
    }
    (b.1, b.2)
}

fn main() -> anyhow::Result<()> {
    let a = dcm_sim::diag::numeric_args();
    let n = a[0];
    let env = dcm_sim::diag::env_from_vars()?;
    let mut total = vec![[0.0; RATIOS.len()]; LENGTHS.len()];
    let mut ctotal = vec![[0.0; RATIOS.len()]; LENGTHS.len()];
    for &t in &a[1..] {
        let s = dcm_sim::diag::scenario_from_vars()?;
        let s = dcm_sim::sweep::sweep_team(&env, &s, n, t)?;
        let mut sink = Lml {
            gp: DenseGp::new(s.gp.budget, 16),
            every: 10,
            seen: 0,
            sum: vec![[0.0; RATIOS.len()]; LENGTHS.len()],
            csum: vec![[0.0; RATIOS.len()]; LENGTHS.len()],
            snaps: 0,
        };
        let r = dcm_sim::diag::run_dcm(&env, &s, &mut sink)?;
        let prog = r.summary().progress();
        let (l, ratio) = best(&sink.sum);
        let k = sink.snaps.max(1) as f64;
        print!(
            "trial {t}: progress {prog:.2}, {} snapshots, best l {l} ratio {ratio} | per-point LML at the best ratio by l:",
            sink.snaps
        );
        let ri = RATIOS.iter().position(|r| *r == ratio).unwrap_or(0);
        let li = LENGTHS.iter().position(|v| *v == l).unwrap_or(0);
        print!(" c {:.3} |", sink.csum[li][ri] / k);
        for (li, row) in sink.csum.iter().enumerate() {
            for (rj, v) in row.iter().enumerate() {
                ctotal[li][rj] += v / k;
            }
        }
        for (li, row) in sink.sum.iter().enumerate() {
            print!(" {}:{:.3}", LENGTHS[li], row[ri] / k);
            for (rj, v) in row.iter().enumerate() {
                total[li][rj] += v / k;
            }
        }
        println!();
    }
    let (l, ratio) = best(&total);
    let ntr = (a.len() - 1).max(1) as f64;
    let li = LENGTHS.iter().position(|v| *v == l).unwrap_or(0);
    let ri = RATIOS.iter().position(|r| *r == ratio).unwrap_or(0);
    println!(
        "all trials: best l {l} ratio {ratio}, mean c there {:.3}",
        ctotal[li][ri] / ntr
    );
    for (li, row) in total.iter().enumerate() {
        print!("  l {:4}:", LENGTHS[li]);
        for v in row {
            print!(" {v:9.3}");
        }
        println!();
    }
    Ok(())
}
