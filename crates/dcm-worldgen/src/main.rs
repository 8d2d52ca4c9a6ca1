//! `dcm-worldgen`: generate synthetic DCM-RSSI worlds and compare their statistics with the
//! shipped survey (see `dcm-worldgen --help` and `docs/WORLDS.md`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use dcm_world::RssiDataset;
use dcm_worldgen::calibrate::{calibrate, generated_stats, wall_fit};
use dcm_worldgen::generate::{LAYOUT_FILE, diff, write};
use dcm_worldgen::stats::{Column, markdown_table};
use dcm_worldgen::{LayoutFile, Provenance, RadioParams, check_world, generate, stats};

/// `println!` that stops quietly when stdout is closed (e.g. piped into `head`).
macro_rules! out {
    ($($arg:tt)*) => {
        emit(&format!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` with the same behaviour.
macro_rules! out_raw {
    ($($arg:tt)*) => {
        emit(&format!($($arg)*))
    };
}

fn emit(text: &str) {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    match stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => {
            eprintln!("dcm-worldgen: writing to stdout: {e}");
            std::process::exit(1);
        }
    }
}

#[derive(Parser)]
#[command(
    name = "dcm-worldgen",
    about = "Synthetic worlds in the DCM-RSSI format, calibrated on the shipped survey"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Generates a world folder from a layout and a seed, checks that it loads and that the
    /// ground truths build on it, and prints its statistics.
    Gen {
        /// Layout file (TOML).
        #[arg(long)]
        layout: PathBuf,
        /// Seed of every random draw.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder (created; an existing folder must be an earlier dcm-worldgen output).
        #[arg(long)]
        out: PathBuf,
        /// Write into a non-empty folder that is not a dcm-worldgen output.
        #[arg(long)]
        force: bool,
    },
    /// Prints the calibration statistics of world folders (any DCM-RSSI folder) as a
    /// Markdown table, one column per folder. The multi-wall rows use the folder's own
    /// layout.toml, or `--walls` for folders without one.
    Stats {
        /// World folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Layout whose walls and boxes apply to folders without a layout.toml (e.g. the
        /// replica of the shipped arena).
        #[arg(long)]
        walls: Option<PathBuf>,
    },
    /// Regenerates generated folders from their own layout.toml and seed and reports any file
    /// that differs.
    Verify {
        /// Generated world folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
    },
    /// Fits the radio model's parameters to a real survey by moment matching on a layout that
    /// replicates the surveyed site; prints the multi-wall fit, every step and the result as
    /// a `[radio]` table.
    Calibrate {
        /// Layout replicating the surveyed site.
        #[arg(
            long,
            default_value = "crates/dcm-worldgen/layouts/dcm-rssi-replica.toml"
        )]
        layout: PathBuf,
        /// The real survey.
        #[arg(long, default_value = "data/dcm-rssi")]
        target: PathBuf,
        /// Seeds whose statistics are averaged at every step.
        #[arg(long, default_value = "1,2,3,4,5,6", value_delimiter = ',')]
        seeds: Vec<u64>,
        /// Steps.
        #[arg(long, default_value_t = 12)]
        iterations: usize,
    },
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Gen {
            layout,
            seed,
            out,
            force,
        } => gen_cmd(&layout, seed, &out, force),
        Cmd::Stats { dirs, walls } => stats_cmd(&dirs, walls.as_deref()),
        Cmd::Verify { dirs } => verify_cmd(&dirs),
        Cmd::Calibrate {
            layout,
            target,
            seeds,
            iterations,
        } => calibrate_cmd(&layout, &target, &seeds, iterations),
    }
}

fn gen_cmd(layout: &Path, seed: u64, out: &Path, force: bool) -> Result<()> {
    let lf = LayoutFile::load(layout).with_context(|| format!("layout {}", layout.display()))?;
    let g = generate(&lf, seed).with_context(|| format!("generating {}", lf.layout.name))?;
    write(&g, out, force).with_context(|| format!("writing {}", out.display()))?;
    let check = check_world(out)
        .with_context(|| format!("the generated world {} does not load", out.display()))?;
    let bytes: usize = g.files.values().map(Vec::len).sum();
    let s = &g.summary;
    out!(
        "wrote {} ({} files, {:.2} MB): {} grid points, {} transmitter files, {} samples, \
         {:.1} m^2 free ({:.1} m^2 navigable at {} m clearance); loads, smooth/nearest truths \
         and reading model build",
        out.display(),
        g.files.len(),
        bytes as f64 / 1e6,
        s.grid_points,
        check.transmitters,
        check.samples,
        check.free_area,
        check.navigable_area,
        dcm_worldgen::ROBOT_CLEARANCE
    );
    let column = Column {
        name: lf.layout.name.clone(),
        stats: stats(&g.dataset)?,
        walls: Some(wall_fit(&lf, &g.dataset)?),
    };
    out!("\n{}", markdown_table(&[column]));
    Ok(())
}

fn stats_cmd(dirs: &[PathBuf], walls: Option<&Path>) -> Result<()> {
    let fallback = walls
        .map(|p| LayoutFile::load(p).with_context(|| format!("layout {}", p.display())))
        .transpose()?;
    let mut columns = Vec::new();
    for dir in dirs {
        let ds = RssiDataset::load(dir).with_context(|| format!("loading {}", dir.display()))?;
        let name = dir
            .file_name()
            .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into());
        let own = dir.join(LAYOUT_FILE);
        let layout = if own.is_file() {
            Some(LayoutFile::load(&own)?)
        } else {
            fallback.clone()
        };
        let walls = layout.map(|l| wall_fit(&l, &ds)).transpose()?;
        columns.push(Column {
            name,
            stats: stats(&ds)?,
            walls,
        });
    }
    out_raw!("{}", markdown_table(&columns));
    Ok(())
}

fn verify_cmd(dirs: &[PathBuf]) -> Result<()> {
    let mut bad = 0;
    for dir in dirs {
        let prov = Provenance::load(dir)?;
        let lf = LayoutFile::load(&dir.join(LAYOUT_FILE))?;
        let g = generate(&lf, prov.seed)?;
        let d = diff(&g, dir)?;
        if d.is_empty() {
            out!(
                "{}: identical ({} files, seed {})",
                dir.display(),
                g.files.len(),
                prov.seed
            );
        } else {
            bad += 1;
            out!("{}: {} difference(s)", dir.display(), d.len());
            for line in d {
                out!("  {line}");
            }
        }
    }
    if bad > 0 {
        bail!("{bad} folder(s) differ from their regeneration");
    }
    Ok(())
}

fn calibrate_cmd(layout: &Path, target: &Path, seeds: &[u64], iterations: usize) -> Result<()> {
    let lf = LayoutFile::load(layout).with_context(|| format!("layout {}", layout.display()))?;
    let real =
        RssiDataset::load(target).with_context(|| format!("loading {}", target.display()))?;
    let t = stats(&real)?;
    let fit = wall_fit(&lf, &real)?;
    out!(
        "multi-wall fit on {}: A = {:.2} dB, n = {:.3}, residual std {:.2} dB",
        target.display(),
        fit.a_db,
        fit.n,
        fit.resid_std
    );
    for o in &fit.obstacles {
        out!(
            "  {}: {:.2} dB ({} samples cross it; the layout says {} dB)",
            o.name,
            o.fitted,
            o.samples,
            o.configured
        );
    }
    let start = lf.layout.radio;
    let cal = calibrate(&lf, &t, seeds, iterations, start)?;
    out!("\nstep | A | n | resid | asym | offset | local | corr0.2 | corr0.5");
    out!("real | {}", line(&t));
    for (i, s) in cal.steps.iter().enumerate() {
        let g = &s.stats;
        out!("{i} | {}", line(g));
    }
    let last = generated_stats(&lf, cal.params, seeds)?;
    out!("final | {}", line(&last));
    let mut lf_final = lf.clone();
    lf_final.layout.radio = cal.params;
    let first = seeds.first().copied().unwrap_or(1);
    let g1 = generate(&lf_final, first)?;
    let columns = [
        Column {
            name: "real".into(),
            stats: t.clone(),
            walls: Some(fit.clone()),
        },
        Column {
            name: format!("replica, seed {first}"),
            stats: stats(&g1.dataset)?,
            walls: Some(wall_fit(&lf_final, &g1.dataset)?),
        },
    ];
    out!("\n{}", markdown_table(&columns));
    if cal.params == RadioParams::default() {
        out!("\n(the calibrated parameters equal the built-in defaults)");
    }
    out!(
        "\n[radio]\n{}",
        toml::to_string(&cal.params).context("formatting the parameters")?
    );
    Ok(())
}

fn line(s: &dcm_worldgen::Stats) -> String {
    format!(
        "{:.2} | {:.3} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2}",
        s.a_db, s.n, s.resid_std, s.asym_std, s.tx_offset_std, s.local_noise, s.corr_02, s.corr_05
    )
}
