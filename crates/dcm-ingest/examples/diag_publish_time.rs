//! Measures the model publish (fill the loaned snapshot in place + send) at q = 1000 over real
//! iceoryx2 shared memory with one subscriber:
//! `cargo run --release -p dcm-ingest --example diag_publish_time [q] [repeats]`.

use std::time::Instant;

use dcm_core::gp::{GpParams, OnlineGp};
use dcm_core::link::BarrierForm;
use dcm_ingest::snapshot::{SnapshotMeta, SnapshotWriter};
use dcm_msgs::ModelSnapshot;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::services::unique_prefix;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let q: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(1000);
    let repeats: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(200);
    let params = GpParams {
        budget: q.max(1),
        ..GpParams::default()
    };
    let mut gp = OnlineGp::new(params, 1)?;
    // A deterministic spread of inputs (no merges): a 4-D lattice walk.
    let mut k = 0u64;
    while gp.len() < q {
        let f = |s: u64| ((k.wrapping_mul(s) % 1009) as f64) / 1009.0 * 8.0 - 4.0;
        gp.add([f(7), f(13), f(29), f(31)], (k % 17) as f64 - 8.0)?;
        k += 1;
    }
    gp.refresh();
    let mut writer = SnapshotWriter::new(
        SnapshotMeta {
            sigma_f: params.sigma_f,
            length: params.length,
            eps: -25.0,
            barrier: BarrierForm::default(),
        },
        params.budget,
    );
    let prefix = unique_prefix("pubtime");
    let node = DcmNode::new("publish-time", &prefix)?;
    let mut out = node.outbox::<ModelSnapshot>()?;
    let mut sub = node.latest::<ModelSnapshot>()?;
    let mut times = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t0 = Instant::now();
        out.publish_in_place(|m| writer.fill(&mut gp, 1, m))?;
        times.push(t0.elapsed().as_secs_f64() * 1e6);
        sub.poll()?;
    }
    // The fill alone, into process memory.
    let mut boxed = ModelSnapshot::boxed();
    let mut fill = vec![];
    for _ in 0..repeats.min(100) {
        boxed.truncate(0)?;
        let t0 = Instant::now();
        writer.fill(&mut gp, 1, &mut boxed)?;
        fill.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    fill.sort_by(f64::total_cmp);
    println!(
        "q = {q}: fill only (heap): median {:.0} us",
        fill[fill.len() / 2]
    );
    let got = sub.get().ok_or("nothing received")?;
    assert_eq!(got.q()?, q);
    // The first publishes fault in fresh shared-memory chunks; report the steady state too.
    let warm = &mut times[8.min(repeats)..].to_vec();
    warm.sort_by(f64::total_cmp);
    let pct = |p: f64| warm[((warm.len() as f64 - 1.0) * p) as usize];
    println!(
        "q = {q}: publish (fill + send), {} repeats after 8 warm-up: median {:.0} us, p90 {:.0} us, p99 {:.0} us, max {:.0} us; first {:.0} us",
        warm.len(),
        pct(0.5),
        pct(0.9),
        pct(0.99),
        warm[warm.len() - 1],
        times[0]
    );
    Ok(())
}
