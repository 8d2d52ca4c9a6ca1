//! `dcm-bench`: the latency benchmarks of the dcm stack (see the crate docs and
//! `dcm-bench --help`).

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use dcm_bench::scene::Env;
use dcm_bench::suite::{self, Opts};
use dcm_bench::{ctrl, ipc, report};

#[derive(Parser)]
#[command(
    name = "dcm-bench",
    about = "Latency benchmarks of the dcm stack (issue 4)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Args, Clone)]
struct Common {
    /// Results folder (CSV tables; `report` also writes report.md and the plots here).
    #[arg(long, default_value = "results/bench")]
    out: PathBuf,
    /// The quick suite (fewer cells and samples; what `cargo bench` runs).
    #[arg(long)]
    quick: bool,
}

#[derive(Subcommand)]
enum Cmd {
    /// Controller step (`Tick::run`, and the same planner with exact ranking for comparison)
    /// vs team size N and GP size Q; then the comparison of their trees (quality.csv).
    Step {
        #[command(flatten)]
        common: Common,
        /// Team sizes.
        #[arg(long, value_delimiter = ',', default_values_t = ctrl::SIZES)]
        sizes: Vec<usize>,
        /// GP active-set sizes.
        #[arg(long, value_delimiter = ',', default_values_t = ctrl::GP_SIZES)]
        gp_sizes: Vec<usize>,
        /// Skip the exact-ranking comparison and the quality check.
        #[arg(long)]
        no_compare: bool,
        /// Scenario whose control and evaluation settings the step uses (default: the
        /// shipped config/paper-5.toml).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Before each cell, wait at most this long (s) for other processes to leave the
        /// CPUs (0: do not wait; the column others_cpus records the load either way).
        #[arg(long, default_value_t = 10.0)]
        quiet_wait: f64,
    },
    /// GP append + evict vs refactorising; snapshot publishing.
    Ingest {
        #[command(flatten)]
        common: Common,
    },
    /// Ingest throughput against team size only (part of `ingest`).
    IngestThroughput {
        #[command(flatten)]
        common: Common,
    },
    /// The QP alone vs team size.
    Qp {
        #[command(flatten)]
        common: Common,
    },
    /// iceoryx2 hop and round trip between two processes, UDP loopback as the reference.
    Ipc {
        #[command(flatten)]
        common: Common,
        /// Run both processes under SCHED_FIFO (writes ipc-rt.csv).
        #[arg(long)]
        rt: bool,
    },
    /// Telemetry in -> command out through the three daemons (N = 5, 20, 50, 100).
    E2e {
        #[command(flatten)]
        common: Common,
        /// Team sizes (5: the shipped scenario; others: random teams on its world).
        #[arg(long, value_delimiter = ',', default_values_t = suite::E2E_SIZES)]
        sizes: Vec<usize>,
    },
    /// The full stack for `--minutes` with data accumulating; writes soak.csv.
    Soak {
        /// Results folder.
        #[arg(long, default_value = "results/bench")]
        out: PathBuf,
        /// Length (minutes).
        #[arg(long, default_value_t = 30)]
        minutes: usize,
        /// New task places this often (s).
        #[arg(long, default_value_t = 60.0)]
        retask_s: f64,
    },
    /// Runs every suite except the soak (unless --reuse) and writes report.md and the plots;
    /// a soak.csv already in the folder is included.
    Report {
        #[command(flatten)]
        common: Common,
        /// Only render from the CSV tables already in the folder.
        #[arg(long)]
        reuse: bool,
        /// Suites to skip (step, ingest, qp, ipc, e2e).
        #[arg(long, value_delimiter = ',')]
        skip: Vec<String>,
    },
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some(ipc::PEER_ARG) {
        return ipc::peer_main(&args[2..]);
    }
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Step {
            common,
            sizes,
            gp_sizes,
            no_compare,
            quiet_wait,
            scenario,
        } => {
            let o = opts(&common);
            suite::write_machine(&o)?;
            let env = match &scenario {
                Some(p) => Env::load_from(&dcm_world::default_world_dir(), p)?,
                None => Env::load()?,
            };
            suite::step(
                &env,
                &o,
                &sizes,
                &gp_sizes,
                !no_compare,
                std::time::Duration::from_secs_f64(quiet_wait.max(0.0)),
            )?;
            if !no_compare {
                suite::quality(&env, &o)?;
            }
        }
        Cmd::Ingest { common } => {
            let o = opts(&common);
            suite::ingest(&Env::load()?, &o, &ctrl::GP_SIZES)?;
        }
        Cmd::IngestThroughput { common } => {
            let o = opts(&common);
            suite::ingest_throughput(&Env::load()?, &o)?;
        }
        Cmd::Qp { common } => {
            let o = opts(&common);
            suite::qp(&Env::load()?, &o, &ctrl::SIZES)?;
        }
        Cmd::Ipc { common, rt } => {
            suite::ipc(&opts(&common), rt)?;
        }
        Cmd::E2e { common, sizes } => {
            let o = opts(&common);
            suite::e2e(&Env::load()?, &o, &sizes)?;
        }
        Cmd::Soak {
            out,
            minutes,
            retask_s,
        } => {
            suite::soak(&Env::load()?, &out, minutes, retask_s)?;
        }
        Cmd::Report {
            common,
            reuse,
            skip,
        } => {
            let o = opts(&common);
            if !reuse {
                report::run_all(&o, &skip)?;
            }
            let md = report::render(&o.out)?;
            println!("{md}");
            println!("wrote {}", o.out.join("report.md").display());
        }
    }
    Ok(())
}

fn opts(c: &Common) -> Opts {
    Opts {
        out: c.out.clone(),
        quick: c.quick,
    }
}
