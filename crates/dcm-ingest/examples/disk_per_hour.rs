//! Disk use of the sample log per hour at 20 robots x 19 peers x 20 Hz (7600 accepted
//! samples/s), written through the real `SampleLog` with one flush per 50 ms loop, bounded
//! at `ingest.max_log_mb` (argument 1, MiB, default 256; 0 = unbounded). Prints the bytes on
//! disk at the end and at most, the bytes written and the records compacted.
//!
//! `cargo run --release -p dcm-ingest --example disk_per_hour -- 256 3600`

use std::time::Instant;

use dcm_core::data::DataRule;
use dcm_ingest::samplelog::{HEADER_LEN, LogRecord, RECORD_LEN, SampleLog};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let max_mb: u64 = args.next().map_or(Ok(256), |a| a.parse())?;
    let seconds: u64 = args.next().map_or(Ok(3600), |a| a.parse())?;
    let dir = std::env::temp_dir().join(format!("dcm-disk-per-hour-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let rule = DataRule::default();
    let (mut log, _) = SampleLog::open(&dir, &rule, false, |_| {})?;
    log.set_max_bytes((max_mb > 0).then_some(max_mb << 20));
    let (robots, hz, loop_hz) = (20u64, 20u64, 20u64);
    let per_s = robots * (robots - 1) * hz;
    let per_loop = per_s / loop_hz;
    let t0 = Instant::now();
    let mut peak = 0u64;
    let mut k = 0u64;
    for _ in 0..seconds * loop_hz {
        for _ in 0..per_loop {
            let tx = (k % robots) as u16;
            log.append(&LogRecord {
                stamp_ns: k * (1_000_000_000 / per_s),
                tx,
                rx: ((tx as u64 + 1 + k / robots % (robots - 1)) % robots) as u16,
                rssi_db: -20.0 - (k % 17) as f32,
                tx_pos: [-3.0 + (k % 1000) as f64 * 1e-3, 1.0],
                rx_pos: [-2.0, 0.5 + (k % 777) as f64 * 1e-3],
            });
            k += 1;
        }
        log.flush()?;
        peak = peak.max(log.good_len());
    }
    log.sync()?;
    let c = *log.counters();
    let on_disk = std::fs::metadata(log.path())?.len();
    let in_file = (on_disk - HEADER_LEN as u64) / RECORD_LEN as u64;
    println!(
        "{seconds} s at {robots} robots x {} peers x {hz} Hz = {k} samples ({per_s}/s); bound {max_mb} MiB; \
         on disk at the end {on_disk} B ({:.1} MiB), at most {peak} B ({:.1} MiB); \
         unbounded it would be {} B ({:.2} GB); compactions {}, records removed {} (+ {in_file} in the file = {}); \
         took {:.1} s",
        robots - 1,
        on_disk as f64 / 1048576.0,
        peak as f64 / 1048576.0,
        HEADER_LEN as u64 + k * RECORD_LEN as u64,
        (HEADER_LEN as u64 + k * RECORD_LEN as u64) as f64 / 1e9,
        c.compactions,
        c.compacted,
        c.compacted + in_file,
        t0.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
