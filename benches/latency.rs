//! `cargo bench`: the quick suite of the latency benchmarks (crates/dcm-bench). Prints one line
//! per result and writes the CSV tables, `report.md` and the plots to
//! `target/dcm-bench-quick/`. The full suite, the end-to-end run through the daemons and the
//! soak: `cargo run --release -p dcm-bench -- report` and `-- soak --minutes 30`.

use std::path::PathBuf;

use dcm_bench::report;
use dcm_bench::suite::Opts;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    // The IPC benchmark starts this executable again as its peer process.
    if args.get(1).map(String::as_str) == Some(dcm_bench::ipc::PEER_ARG) {
        return Ok(dcm_bench::ipc::peer_main(&args[2..])?);
    }
    let out = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/target/dcm-bench-quick"
    ));
    let opts = Opts {
        out: out.clone(),
        quick: true,
    };
    let m = dcm_bench::machine::MachineInfo::read();
    println!("dcm latency benchmarks, quick suite, on {}", m.line());
    // The end-to-end run needs the daemons built; `dcm-bench report` runs it.
    report::run_all(&opts, &["e2e".to_string()])?;
    report::render(&out)?;
    println!("wrote {}", out.join("report.md").display());
    Ok(())
}
