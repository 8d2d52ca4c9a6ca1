//! `cargo run -p dcm-record --example mcap_info -- run.mcap`: every topic of a recording
//! (with its rotation parts) with its schema, message count, bytes and time span.

use std::collections::BTreeMap;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let Some(path) = std::env::args().nth(1) else {
        return Err("usage: mcap_info FILE.mcap".into());
    };
    let rec = dcm_record::reader::read_parts(std::path::Path::new(&path))?;
    let mut topics: BTreeMap<&str, (String, u64, u64, u64, u64)> = BTreeMap::new();
    for m in &rec.messages {
        let e = topics
            .entry(m.topic.as_str())
            .or_insert((m.schema.clone(), 0, 0, u64::MAX, 0));
        e.1 += 1;
        e.2 += m.data.len() as u64;
        e.3 = e.3.min(m.log_time);
        e.4 = e.4.max(m.log_time);
    }
    let size: u64 = rec
        .files
        .iter()
        .filter_map(|f| std::fs::metadata(f).ok())
        .map(|m| m.len())
        .sum();
    println!(
        "{} file(s), {:.2} MB, {} messages",
        rec.files.len(),
        size as f64 / 1e6,
        rec.messages.len()
    );
    println!(
        "| topic | schema | messages | bytes | span (s) | rate (Hz) |\n|---|---|---|---|---|---|"
    );
    for (t, (schema, n, bytes, t0, t1)) in &topics {
        let span = (t1 - t0) as f64 * 1e-9;
        let rate = if span > 0.0 {
            (n - 1) as f64 / span
        } else {
            0.0
        };
        println!("| {t} | {schema} | {n} | {bytes} | {span:.2} | {rate:.1} |");
    }
    Ok(())
}
