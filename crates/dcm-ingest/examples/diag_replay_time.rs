//! Measures the start-up replay of a sample log: `cargo run --release -p dcm-ingest --example
//! replay_time [records]`. Writes a log of readings from 5 robots on random walks (so the GP
//! sees the mix of merges, appends and evictions of a real run) into a temporary folder, then
//! times opening it into a fresh GP with the paper-5 scenario's parameters.

use std::time::Instant;

use dcm_core::data::DataRule;
use dcm_core::gp::GpParams;
use dcm_ingest::learner::Learner;
use dcm_ingest::samplelog::{LogRecord, SampleLog};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(200_000);
    let rule = DataRule::default();
    let params = GpParams {
        sigma_f: 5.0,
        length: 0.4,
        noise_var: 6.0,
        budget: 1000,
        merge_radius: 0.05,
        count_cap: 4,
        ..Default::default()
    };
    let dir = std::env::temp_dir().join(format!("dcm-replay-time-{}", std::process::id()));
    let (mut log, _) = SampleLog::open(&dir, &rule, false, |_| {})?;
    let mut pos = [[0.0f64; 2]; 5];
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut rnd = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for k in 0..n {
        let tx = k % 5;
        let rx = (k / 5 + 1 + tx) % 5;
        let rx = if rx == tx { (rx + 1) % 5 } else { rx };
        for p in pos.iter_mut() {
            p[0] = (p[0] + 0.004 * rnd()).clamp(-4.0, 4.0);
            p[1] = (p[1] + 0.004 * rnd()).clamp(-4.0, 4.0);
        }
        log.append(&LogRecord {
            stamp_ns: k as u64,
            tx: tx as u16,
            rx: rx as u16,
            rssi_db: -20.0 + 4.0 * rnd() as f32,
            tx_pos: pos[tx],
            rx_pos: pos[rx],
        });
        if k % 8192 == 0 {
            log.flush()?;
        }
    }
    log.sync()?;
    drop(log);
    let mut l = Learner::new(rule, params)?;
    let t0 = Instant::now();
    let (_log, rep) = SampleLog::open(&dir, &rule, false, |r| {
        l.replay(r);
    })?;
    l.refresh();
    let dt = t0.elapsed();
    let c = l.counts();
    println!(
        "replayed {} records in {:.2} s ({:.2} us/record): q {}, merged {}, appended {}, evicted {}",
        rep.records(),
        dt.as_secs_f64(),
        dt.as_secs_f64() * 1e6 / rep.records().max(1) as f64,
        l.gp().len(),
        c.merged,
        c.appended,
        c.evicted
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
