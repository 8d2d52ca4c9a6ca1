//! `dcm-sim`: offline experiments (see `dcm-sim --help`).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use dcm_sim::run::{
    DEFAULT_LEARN_RATE, DEFAULT_PUBLISH_HZ, RunMethod, SimIngest, build_env_with, run_recorded,
    run_with, truth_of,
};
use dcm_sim::{csv, plot, sweep};
use dcm_world::World;
use dcm_world::scenario::{Scenario, ScenarioExt};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "dcm-sim",
    about = "Offline lockstep experiments of DCM and MCCST on a DCM-RSSI world"
)]
struct Cli {
    /// World folder in the DCM-RSSI format (default: the shipped dataset).
    #[arg(long, global = true)]
    world: Option<PathBuf>,
    /// Model snapshots per simulated second for the deployed planner (the site's
    /// `ingest.publish_hz`).
    #[arg(long, global = true, default_value_t = DEFAULT_PUBLISH_HZ)]
    publish_hz: f64,
    /// GP updates per simulated second of the simulated ingest (what the ingest process learns
    /// on the reference machine); faster readings are merged per link as the ingest merges
    /// them. 0: learn every accepted reading at once.
    #[arg(long, global = true, default_value_t = DEFAULT_LEARN_RATE)]
    learn_rate: f64,
    /// Another interpolation of the same data as the smooth truth: the kernel bandwidths
    /// over transmitter and receiver positions, in metres (`BW_TX,BW_RX`; default 0.2,0.1).
    /// The readings, the oracle, the random starts and the judge all use it.
    #[arg(long, global = true, value_delimiter = ',')]
    truth_bw: Option<Vec<f64>>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// One scenario with one or more methods: per-step CSV and PNG plots.
    Experiment {
        /// Scenario file.
        #[arg(long, default_value = "config/paper-5.toml")]
        scenario: PathBuf,
        /// Methods: dcm (the controller's deployed planner), dcm-exact (the exact online GP
        /// everywhere, for comparison), oracle (the truth as the barrier: a diagnostic),
        /// mccst-<R_c> (e.g. mccst-0.7), or `all` (dcm, mccst-0.7, mccst-1.2).
        #[arg(long, default_value = "all", value_delimiter = ',')]
        methods: Vec<String>,
        /// Override the scenario's step count.
        #[arg(long)]
        steps: Option<usize>,
        /// Override the scenario's truth (`smooth` or `nearest`).
        #[arg(long)]
        truth: Option<String>,
        /// Output folder.
        #[arg(long, default_value = "results/experiment")]
        out: PathBuf,
        /// The MCAP recording (default: `<out>/<method>.mcap`, next to the CSV). With several
        /// methods each gets `<stem>-<method>.mcap` beside this path.
        #[arg(long)]
        mcap: Option<PathBuf>,
        /// Write no MCAP recording.
        #[arg(long)]
        no_mcap: bool,
        /// Bound of one recording part (MiB of messages; 0: one file): past it the recording
        /// goes on in `<stem>.1.mcap`, `<stem>.2.mcap`, ...
        #[arg(long, default_value_t = dcm_sim::record::DEFAULT_MAX_MB)]
        mcap_max_mb: u64,
    },
    /// Replays a recording of `experiment` through the controller's policy and compares the
    /// commands it computes with the recorded ones (exit status 1 when any differs).
    Replay {
        /// The recording (its first part).
        mcap: PathBuf,
        /// Drop the recorded model snapshots (a negative control: the commands then differ;
        /// `experiment` recordings).
        #[arg(long)]
        drop_models: bool,
        /// The site of a `dcm-monitor` recording (default: the one it names).
        #[arg(long)]
        site: Option<PathBuf>,
    },
    /// Team sizes x seeded trials x methods: a summary table and error-bar plots.
    Sweep {
        /// Base scenario (parameters; robots are replaced by random teams).
        #[arg(long, default_value = "config/paper-5.toml")]
        scenario: PathBuf,
        /// Team sizes.
        #[arg(long, default_value = "5,10,15,20", value_delimiter = ',')]
        sizes: Vec<usize>,
        /// Trials per team size.
        #[arg(long, default_value_t = 10)]
        trials: usize,
        /// Methods (as for `experiment`).
        #[arg(long, default_value = "all", value_delimiter = ',')]
        methods: Vec<String>,
        /// Override the step count.
        #[arg(long)]
        steps: Option<usize>,
        /// Override the truth (`smooth` or `nearest`).
        #[arg(long)]
        truth: Option<String>,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// World folders to sweep over, each with its own random teams (default: `--world`,
        /// or the shipped dataset).
        #[arg(long, value_delimiter = ',')]
        worlds: Vec<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "results/sweep")]
        out: PathBuf,
    },
    /// Draws a recording (`experiment`'s or `dcm-monitor`'s) from above: the robots' paths,
    /// the last tree coloured by h (dB labels), the task places.
    Render {
        /// The recording (its first part).
        mcap: PathBuf,
        /// The PNG to write.
        #[arg(long, default_value = "recording.png")]
        out: PathBuf,
    },
    /// Learns sigma_f, l and the noise variance by maximum marginal likelihood on a random
    /// subsample of the world's survey data (readings >= psi, labels R - eps).
    FitKernel {
        /// Scenario whose eps and psi apply.
        #[arg(long, default_value = "config/paper-5.toml")]
        scenario: PathBuf,
        /// Subsample size.
        #[arg(long, default_value_t = 1500)]
        samples: usize,
        /// Seed of the subsample.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn parse_methods(v: &[String]) -> Result<Vec<RunMethod>> {
    let mut out = vec![];
    for m in v {
        if m == "all" {
            out.extend([RunMethod::DCM, RunMethod::mccst(0.7), RunMethod::mccst(1.2)]);
            continue;
        }
        out.push(RunMethod::parse(m).with_context(|| {
            format!("unknown method `{m}` (dcm, dcm-exact, oracle, mccst-<R_c> with R_c > 0, all)")
        })?);
    }
    Ok(out)
}

fn load_scenario(
    path: &std::path::Path,
    steps: Option<usize>,
    truth: &Option<String>,
) -> Result<Scenario> {
    let mut s = Scenario::load(path)?;
    if let Some(k) = steps {
        s.steps = k;
    }
    if let Some(t) = truth {
        s.truth = match t.as_str() {
            "smooth" => dcm_world::TruthKind::Smooth,
            "nearest" => dcm_world::TruthKind::Nearest,
            o => anyhow::bail!("unknown truth `{o}` (smooth, nearest)"),
        };
    }
    Ok(s)
}

fn replay(mcap: &std::path::Path, drop_models: bool, site: Option<&std::path::Path>) -> Result<()> {
    let t0 = std::time::Instant::now();
    let rec = dcm_record::reader::read_parts(mcap)?;
    let setup: Option<dcm_record::topics::Setup> = match rec.topic(dcm_record::topics::SETUP).next()
    {
        Some(m) => Some(m.json()?),
        None => None,
    };
    if let Some(setup) = setup.filter(|s| s.source == "dcm-monitor") {
        let path = match (site, &setup.site) {
            (Some(p), _) => p.to_path_buf(),
            (None, Some(p)) => PathBuf::from(p),
            (None, None) => anyhow::bail!("the recording names no site: pass --site"),
        };
        let site = dcm_config::Site::load(&path)
            .with_context(|| format!("loading the site {}", path.display()))?;
        let r = dcm_sim::replay_stack::replay_stack(&rec, &site)?;
        println!(
            "replayed {} controller ticks from tick {} ({} snapshots, {} files) in {:.1} s through the controller's tick: {} identical, {} differ (first {:?} {:?}; readings {}; {} with an RSSI batch racing the tick; {} with other batches drained than recorded; {} stopped by a clock as recorded), max wheel difference {} units, {} ticks with inputs missing, {} unpaired",
            r.ticks,
            r.first_tick,
            r.snapshots,
            rec.files.len(),
            t0.elapsed().as_secs_f64(),
            r.identical,
            r.differing,
            r.first_difference,
            r.first_difference_detail,
            if r.readings_pinned {
                "pinned by seq"
            } else {
                "fed by time"
            },
            r.racing,
            r.readings_unpinned,
            r.clock_stops,
            r.max_wheel_diff,
            r.missing_inputs,
            r.unpaired
        );
        if !r.explained() {
            std::process::exit(1);
        }
        return Ok(());
    }
    let r = dcm_sim::replay::replay(&rec, dcm_sim::replay::ReplayOptions { drop_models })?;
    println!(
        "replayed {} steps of {} ({} snapshots, {} files) in {:.1} s: {} steps differ (first {:?}), max |du| = {:e} m/s, max |du_ref| = {:e} m/s",
        r.steps,
        r.method,
        r.snapshots,
        rec.files.len(),
        t0.elapsed().as_secs_f64(),
        r.mismatched_steps,
        r.first_mismatch,
        r.max_abs_diff,
        r.max_abs_diff_u_ref
    );
    if r.mismatched_steps > 0 {
        std::process::exit(1);
    }
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let ingest = SimIngest {
        publish_hz: cli.publish_hz,
        learn_rate: cli.learn_rate,
    };
    if let Cmd::Replay {
        mcap,
        drop_models,
        site,
    } = &cli.cmd
    {
        return replay(mcap, *drop_models, site.as_deref());
    }
    let dir = cli.world.unwrap_or_else(dcm_world::default_world_dir);
    let world = World::load(&dir).with_context(|| format!("loading world {}", dir.display()))?;
    let mut truth_cfg = dcm_world::SmoothConfig::default();
    if let Some(bw) = &cli.truth_bw {
        let [tx, rx] = bw[..] else {
            anyhow::bail!("--truth-bw takes two bandwidths, BW_TX,BW_RX (m)");
        };
        (truth_cfg.bw_tx, truth_cfg.bw_rx) = (tx, rx);
    }
    let env = build_env_with(&world, truth_cfg)?;
    match cli.cmd {
        Cmd::Experiment {
            scenario,
            methods,
            steps,
            truth,
            out,
            mcap,
            no_mcap,
            mcap_max_mb,
        } => {
            let s = load_scenario(&scenario, steps, &truth)?;
            s.validate(&env.map, truth_of(&env, &s))?;
            let methods = parse_methods(&methods)?;
            std::fs::create_dir_all(&out)?;
            let toml = std::fs::read_to_string(&scenario).ok();
            let obstacles = env.map.obstacle_spheres(s.obstacles.spacing);
            let several = methods.len() > 1;
            let mut runs = vec![];
            for m in methods {
                let t0 = std::time::Instant::now();
                let path = match &mcap {
                    _ if no_mcap => None,
                    None => Some(out.join(format!("{}.mcap", m.label()))),
                    Some(p) if several => {
                        let stem = p.file_stem().map_or_else(
                            || "run".to_string(),
                            |f| f.to_string_lossy().into_owned(),
                        );
                        Some(p.with_file_name(format!("{stem}-{}.mcap", m.label())))
                    }
                    Some(p) => Some(p.clone()),
                };
                let r = match &path {
                    None => run_with(&env, &s, m, ingest)?,
                    Some(p) => {
                        let setup = dcm_sim::record::setup_of(
                            &s,
                            toml.clone(),
                            steps,
                            truth.clone(),
                            m,
                            cli.publish_hz,
                            &obstacles,
                        );
                        let mut sink = dcm_sim::record::McapSink::create(
                            p,
                            mcap_max_mb.saturating_mul(1 << 20),
                            &s,
                            &setup,
                        )?;
                        let r = run_recorded(&env, &s, m, ingest, &mut sink)?;
                        let files = sink.finish()?;
                        let bytes: u64 = files
                            .iter()
                            .filter_map(|f| std::fs::metadata(f).ok())
                            .map(|md| md.len())
                            .sum();
                        println!(
                            "recorded {} ({} file(s), {:.1} MB)",
                            p.display(),
                            files.len(),
                            bytes as f64 / 1e6
                        );
                        r
                    }
                };
                let sm = r.summary();
                println!(
                    "{:<10} steps={} D_min={:.3} min lambda2 smooth={:.3} nearest={:.3} disconnected steps smooth={} nearest={} first loss={:?} perturbation={:.4} false-certified steps={} goal dist {:.2}->{:.2} m qp solved/recovered/stopped={:?} gp max={} ({:.1}s)",
                    m.label(),
                    s.steps,
                    sm.d_min,
                    sm.min_lambda2_smooth,
                    sm.min_lambda2_nearest,
                    sm.disconnected_steps_smooth,
                    sm.disconnected_steps_nearest,
                    sm.first_loss_smooth,
                    sm.mean_perturbation,
                    sm.false_certified_steps,
                    sm.goal_dist_start,
                    sm.goal_dist_end,
                    sm.outcomes,
                    sm.gp_max,
                    t0.elapsed().as_secs_f64()
                );
                csv::write(&r, s.dt, &out.join(format!("{}.csv", m.label())))?;
                plot::trajectories(
                    &env,
                    &r,
                    &s.goals(),
                    &out.join(format!("trajectories-{}.png", m.label())),
                )?;
                if m.method == dcm_core::policy::Method::Dcm {
                    plot::prediction(
                        &env,
                        &r,
                        s.barrier,
                        s.data.prior,
                        s.data.eps,
                        0,
                        &out.join(format!("prediction-{}.png", m.label())),
                    )?;
                }
                runs.push(r);
            }
            plot::metrics(&runs, s.control.r_s, s.dt, &out.join("metrics.png"))?;
            println!("wrote {}", out.display());
        }
        Cmd::Sweep {
            scenario,
            sizes,
            trials,
            methods,
            steps,
            truth,
            threads,
            worlds,
            out,
        } => {
            let s = load_scenario(&scenario, steps, &truth)?;
            let methods = parse_methods(&methods)?;
            std::fs::create_dir_all(&out)?;
            let worlds = if worlds.is_empty() {
                vec![dir.clone()]
            } else {
                worlds
            };
            let mut t = vec![];
            for w in &worlds {
                let name = w.file_name().map_or_else(
                    || w.display().to_string(),
                    |f| f.to_string_lossy().into_owned(),
                );
                let wenv = if *w == dir {
                    None
                } else {
                    let wd =
                        World::load(w).with_context(|| format!("loading world {}", w.display()))?;
                    Some(build_env_with(&wd, truth_cfg)?)
                };
                let e = wenv.as_ref().unwrap_or(&env);
                t.extend(sweep::sweep(
                    &name, e, &s, &sizes, trials, &methods, threads, ingest,
                )?);
            }
            let rows = sweep::aggregate(&t, s.control.r_s);
            let md = sweep::markdown(&rows);
            println!("{md}");
            std::fs::write(out.join("summary.md"), &md)?;
            let mut trials_csv = String::from(
                "world,n,trial,method,d_min,min_lambda2_smooth,min_lambda2_nearest,disconnected_steps_smooth,disconnected_steps_nearest,first_loss_smooth,mean_perturbation,goal_dist_start,goal_dist_end,solved,recovered,stopped,gp_max\n",
            );
            for x in &t {
                let m = &x.summary;
                trials_csv.push_str(&format!(
                    "{},{},{},{},{:.4},{:.4},{:.4},{},{},{},{:.5},{:.3},{:.3},{},{},{},{}\n",
                    x.world,
                    x.n,
                    x.trial,
                    x.method,
                    m.d_min,
                    m.min_lambda2_smooth,
                    m.min_lambda2_nearest,
                    m.disconnected_steps_smooth,
                    m.disconnected_steps_nearest,
                    m.first_loss_smooth.map_or(-1, |v| v as i64),
                    m.mean_perturbation,
                    m.goal_dist_start,
                    m.goal_dist_end,
                    m.outcomes[0],
                    m.outcomes[1],
                    m.outcomes[2],
                    m.gp_max
                ));
            }
            std::fs::write(out.join("trials.csv"), trials_csv)?;
            let mut names: Vec<&str> = rows.iter().map(|r| r.world.as_str()).collect();
            names.dedup();
            for name in &names {
                let of: Vec<_> = rows.iter().filter(|r| r.world == *name).cloned().collect();
                let file = if names.len() == 1 {
                    "sweep.png".to_string()
                } else {
                    format!("sweep-{name}.png")
                };
                plot::sweep(&of, &out.join(file))?;
            }
            println!("wrote {}", out.display());
        }
        Cmd::Render { mcap, out } => {
            let rec = dcm_record::reader::read_parts(&mcap)?;
            let name = mcap
                .file_name()
                .map_or_else(String::new, |f| f.to_string_lossy().into_owned());
            plot::recording(
                &env.map,
                &rec,
                &format!("{name}: paths (/tf), last tree (/dcm/tree, h in dB)"),
                &out,
            )?;
            println!("wrote {}", out.display());
        }
        Cmd::Replay { .. } => anyhow::bail!("replay is handled before the world is loaded"),
        Cmd::FitKernel {
            scenario,
            samples,
            seed,
        } => {
            use rand::seq::SliceRandom;
            let s = Scenario::load(&scenario)?;
            let prior = dcm_core::prior::fit_path_loss(
                world.dataset.pairs().map(|(t, r, v)| ((t - r).norm(), v)),
                0.1,
            )
            .context("path-loss fit failed")?;
            println!(
                "path-loss prior fitted on all {} samples: {prior:?}",
                world.dataset.sample_count()
            );
            let mut all: Vec<([f64; 4], f64)> = world
                .dataset
                .pairs()
                .filter(|(_, _, r)| *r >= s.data.psi)
                .map(|(t, r, v)| {
                    let (m, _, _) = prior.label_mean(t, r, s.data.eps);
                    ([t.x, t.y, r.x, r.y], v - s.data.eps - m)
                })
                .collect();
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
            all.shuffle(&mut rng);
            all.truncate(samples);
            let x: Vec<[f64; 4]> = all.iter().map(|a| a.0).collect();
            let y: Vec<f64> = all.iter().map(|a| a.1).collect();
            let scores = dcm_core::fit::grid_search(
                &x,
                &y,
                &[2.0, 3.0, 4.0, 5.0, 6.0],
                &[0.3, 0.5, 0.7, 1.0, 1.4, 2.0],
                &[2.0, 4.0, 5.0, 6.0, 7.0, 9.0],
            );
            println!(
                "{} samples (R >= psi = {} dB), best first:",
                x.len(),
                s.data.psi
            );
            println!("sigma_f  length  noise_var  log_ml");
            for f in scores.iter().take(8) {
                println!(
                    "{:7.1} {:7.2} {:10.1} {:9.1}",
                    f.sigma_f, f.length, f.noise_var, f.log_ml
                );
            }
            let paper = dcm_core::fit::log_marginal_likelihood(&x, &y, 1.0, 0.5, 1e-2);
            println!("the paper's (sigma_f 1, l 0.5, noise 1e-2): {paper:.1}");
        }
    }
    Ok(())
}
