//! `cargo run --release -p dcm-record --example mcap_recompress -- IN.mcap OUT.mcap
//! none|zstd|lz4`: writes a recording's messages again with the given chunk compression
//! through the recorder (as the monitor writes them) and prints the file size and the time the
//! writes and the close took: the numbers of the README's "Compression".

use std::time::Instant;

use dcm_record::{Compression, RecordOptions, Recorder, topics};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, output, compression] = &args[..] else {
        return Err("usage: mcap_recompress IN.mcap OUT.mcap none|zstd|lz4".into());
    };
    let compression: Compression = compression.parse()?;
    let rec = dcm_record::reader::read_parts(std::path::Path::new(input))?;
    let known: Vec<&'static str> = [
        topics::TF,
        topics::ROBOTS,
        topics::SCENE,
        topics::LOG,
        topics::MAP,
        topics::MODEL,
    ]
    .into_iter()
    .chain(topics::JSON_TOPICS)
    .collect();
    let mut out = Recorder::new(Some(RecordOptions {
        path: output.into(),
        max_bytes: 0,
        compression,
    }))?;
    let t0 = Instant::now();
    let mut bytes = 0u64;
    for m in &rec.messages {
        let Some(t) = known.iter().find(|t| **t == m.topic) else {
            continue;
        };
        out.raw(t, m.log_time, &m.data)?;
        bytes += m.data.len() as u64;
    }
    let files = out.close()?;
    let dt = t0.elapsed().as_secs_f64();
    let size: u64 = files
        .iter()
        .filter_map(|f| std::fs::metadata(f).ok())
        .map(|m| m.len())
        .sum();
    println!(
        "{compression:?}: {} messages, {:.1} MB of messages -> {:.2} MB file ({:.1} %), written in {:.3} s ({:.0} MB/s)",
        rec.messages.len(),
        bytes as f64 / 1e6,
        size as f64 / 1e6,
        100.0 * size as f64 / bytes.max(1) as f64,
        dt,
        bytes as f64 / 1e6 / dt
    );
    Ok(())
}
