//! `dcm-gateway`: the stack beyond one machine, over Zenoh.
//!
//! * `dcm-gateway serve --site S`: on the base station. Subscribes to the controller's status
//!   and the robots' states (iceoryx2, like `dcm-monitor`: never on the controller's loop) and
//!   publishes them on Zenoh (`dcm/<ipc_prefix>/status`, `.../telemetry`, JSON); takes task
//!   places from `dcm/<ipc_prefix>/tasks/set`, checks them (one finite place per robot) and
//!   publishes them on the stack's task places service (single writer, held only while
//!   publishing, like `dcm-stack set-tasks`), answering on `.../tasks/ack`. It never opens
//!   the commands service: the robots' command path stays on the base station.
//! * `dcm-gateway remote --connect tcp/HOST:PORT --prefix P`: on another host. Watches the
//!   status through Zenoh only, prints each tick and its latency from the controller's
//!   publication (same host: one clock), and optionally sets task places.

use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use clap::{Parser, Subcommand};
use dcm_config::Site;
use dcm_daemon::Lifecycle;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{ControllerStatus, Message, RobotStates, TaskPlaces, monotonic_ns};
use serde::{Deserialize, Serialize};
use zenoh::Wait;

#[derive(Parser)]
#[command(
    name = "dcm-gateway",
    about = "Bridge the dcm stack's status, telemetry and tasks over Zenoh"
)]
struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// On the base station: iceoryx2 <-> Zenoh.
    Serve {
        /// Site file.
        #[arg(long, default_value = "config/site.toml")]
        site: std::path::PathBuf,
        /// Zenoh endpoints to listen on.
        #[arg(long, default_value = "tcp/127.0.0.1:7447")]
        listen: Vec<String>,
        /// Zenoh endpoints to connect to (routers, other peers).
        #[arg(long)]
        connect: Vec<String>,
        /// Telemetry messages per second.
        #[arg(long, default_value_t = 10.0)]
        telemetry_hz: f64,
    },
    /// On another host: watch the status and set tasks through Zenoh only.
    Remote {
        /// Zenoh endpoints of the gateway.
        #[arg(long, default_value = "tcp/127.0.0.1:7447")]
        connect: Vec<String>,
        /// The stack's `ipc_prefix` (the key expressions' second part).
        #[arg(long, default_value = "dcm")]
        prefix: String,
        /// Watch this long (s).
        #[arg(long, default_value_t = 5.0)]
        watch_s: f64,
        /// Task places to set after the first status, `x,y` per robot separated by `;`.
        #[arg(long)]
        set_tasks: Option<String>,
    },
}

/// `dcm/<prefix>/...` (a prefix with Zenoh's wildcard or reserved characters is refused).
fn key(prefix: &str, leaf: &str) -> Result<String> {
    let p = prefix.trim_matches('/');
    if p.is_empty() || p.contains(['*', '$', '?', '#']) {
        bail!("ipc prefix {prefix:?} cannot be a Zenoh key expression");
    }
    Ok(format!("dcm/{p}/{leaf}"))
}

/// The status as published on Zenoh.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RemoteStatus {
    /// The controller's publish stamp (`CLOCK_MONOTONIC` ns of the base station).
    stamp_ns: u64,
    tick: u64,
    outcome: u32,
    model_seq: u64,
    last_step_us: u32,
    perturbation: Option<f64>,
    min_tree_h: Option<f64>,
    tree: Vec<[u16; 2]>,
}

/// A task request and its answer.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TaskRequest {
    id: u64,
    places: Vec<[f64; 2]>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct TaskAck {
    id: u64,
    accepted: bool,
    reason: String,
}

fn session(listen: &[String], connect: &[String]) -> Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow!("zenoh config {k}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"".into())?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "listen/endpoints", serde_json::to_string(listen)?)?;
    set(&mut c, "connect/endpoints", serde_json::to_string(connect)?)?;
    zenoh::open(c)
        .wait()
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))
}

fn serve(site: &std::path::Path, listen: &[String], connect: &[String], hz: f64) -> Result<()> {
    let site = Site::load(site).context("loading the site")?;
    let prefix = &site.config.ipc_prefix;
    let n = site.config.robots.len();
    let z = session(listen, connect)?;
    let zerr = |e: zenoh::Error| anyhow!("zenoh: {e}");
    let status_pub = z
        .declare_publisher(key(prefix, "status")?)
        .wait()
        .map_err(zerr)?;
    let telemetry_pub = z
        .declare_publisher(key(prefix, "telemetry")?)
        .wait()
        .map_err(zerr)?;
    let ack_pub = z
        .declare_publisher(key(prefix, "tasks/ack")?)
        .wait()
        .map_err(zerr)?;
    let tasks_sub = z
        .declare_subscriber(key(prefix, "tasks/set")?)
        .wait()
        .map_err(zerr)?;
    let node = DcmNode::new("dcm-gateway", prefix)?;
    let mut status = node.inbox::<ControllerStatus>()?;
    let mut states = node.latest::<RobotStates>()?;
    let signals = dcm_daemon::Signals::install().context("installing signal handlers")?;
    let stop = signals.shutdown_flag();
    let period = Duration::from_secs_f64(1.0 / hz.clamp(0.1, 100.0));
    let mut next_telemetry = Instant::now();
    // The task places writer, held only around a publication (single-writer service).
    let mut tasks_out: Option<(dcm_msgs::ports::Outbox<TaskPlaces>, Instant)> = None;
    let (mut sent, mut bad) = (0u64, 0u64);
    println!("dcm-gateway: serving prefix {prefix:?} on {listen:?}");
    while !stop.load(Ordering::Relaxed) {
        let mut got = 0;
        let d = status.drain(64, |s| {
            let msg = RemoteStatus {
                stamp_ns: s.header().stamp_ns,
                tick: s.tick,
                outcome: s.outcome,
                model_seq: s.model_seq,
                last_step_us: s.last_step_us,
                perturbation: s.perturbation.is_finite().then_some(s.perturbation),
                min_tree_h: s.min_tree_h.is_finite().then_some(s.min_tree_h),
                tree: s.tree().map(<[_]>::to_vec).unwrap_or_default(),
            };
            let ok = serde_json::to_vec(&msg)
                .ok()
                .is_some_and(|b| status_pub.put(b).wait().is_ok());
            if ok {
                sent += 1;
            } else {
                bad += 1;
            }
        })?;
        got += d.accepted;
        if Instant::now() >= next_telemetry {
            next_telemetry += period;
            states.poll()?;
            if let Some(s) = states.get()
                && let Ok(robots) = s.as_slice()
            {
                let msg = dcm_record::topics::States::from_robots(
                    s.header().stamp_ns,
                    s.header().seq,
                    robots,
                );
                if let Ok(b) = serde_json::to_vec(&msg) {
                    let _ = telemetry_pub.put(b).wait();
                }
            }
        }
        while let Ok(Some(sample)) = tasks_sub.try_recv() {
            got += 1;
            let bytes = sample.payload().to_bytes();
            let (id, result) = match serde_json::from_slice::<TaskRequest>(&bytes) {
                Err(e) => (0, Err(format!("not a task request: {e}"))),
                Ok(r) if r.places.len() != n => (
                    r.id,
                    Err(format!("{} places for {n} robots", r.places.len())),
                ),
                Ok(r) if !r.places.iter().flatten().all(|v| v.is_finite()) => {
                    (r.id, Err("a place is not finite".into()))
                }
                Ok(r) => {
                    let out = match tasks_out.take() {
                        Some((o, _)) => Ok(o),
                        None => node.outbox::<TaskPlaces>(),
                    };
                    let res = out.map_err(|e| e.to_string()).and_then(|mut o| {
                        let r = o
                            .publish_in_place(|m: &mut TaskPlaces| {
                                m.clear();
                                for p in &r.places {
                                    m.push(*p)?;
                                }
                                m.validate()
                            })
                            .map(|_| ())
                            .map_err(|e| e.to_string());
                        tasks_out = Some((o, Instant::now()));
                        r
                    });
                    (r.id, res)
                }
            };
            let ack = TaskAck {
                id,
                accepted: result.is_ok(),
                reason: result.err().unwrap_or_default(),
            };
            tracing::info!("task request {id}: {ack:?}");
            if let Ok(b) = serde_json::to_vec(&ack) {
                let _ = ack_pub.put(b).wait();
            }
        }
        // Let go of the single writer once the controller had time to take the places
        // (history 1 keeps them for a controller that restarts).
        if tasks_out
            .as_ref()
            .is_some_and(|(_, t)| t.elapsed() > Duration::from_secs(1))
        {
            tasks_out = None;
        }
        if got == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    tracing::info!("forwarded {sent} statuses ({bad} failed)");
    Ok(())
}

fn parse_places(s: &str) -> Result<Vec<[f64; 2]>> {
    s.split(';')
        .filter(|g| !g.trim().is_empty())
        .map(|g| {
            let v: Vec<f64> = g
                .split(',')
                .map(|c| c.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .with_context(|| format!("`{g}` is not `x,y`"))?;
            match v[..] {
                [x, y] => Ok([x, y]),
                _ => bail!("`{g}` is not `x,y`"),
            }
        })
        .collect()
}

fn remote(connect: &[String], prefix: &str, watch_s: f64, set_tasks: Option<&str>) -> Result<()> {
    let z = session(&[], connect)?;
    let zerr = |e: zenoh::Error| anyhow!("zenoh: {e}");
    let status = z
        .declare_subscriber(key(prefix, "status")?)
        .wait()
        .map_err(zerr)?;
    let acks = z
        .declare_subscriber(key(prefix, "tasks/ack")?)
        .wait()
        .map_err(zerr)?;
    let tasks = z
        .declare_publisher(key(prefix, "tasks/set")?)
        .wait()
        .map_err(zerr)?;
    let places = set_tasks.map(parse_places).transpose()?;
    let t0 = Instant::now();
    let mut lat = vec![];
    let mut last_tick = None;
    let mut asked = false;
    let mut ack: Option<TaskAck> = None;
    while t0.elapsed().as_secs_f64() < watch_s
        || (places.is_some() && ack.is_none() && t0.elapsed().as_secs_f64() < watch_s + 5.0)
    {
        if let Ok(Some(s)) = status.recv_timeout(Duration::from_millis(50)) {
            let now = monotonic_ns();
            let m: RemoteStatus = serde_json::from_slice(&s.payload().to_bytes())
                .context("a status that is not JSON")?;
            let us = now.saturating_sub(m.stamp_ns) as f64 * 1e-3;
            lat.push(us);
            println!(
                "status tick={} outcome={} tree={} latency_us={us:.0}",
                m.tick,
                m.outcome,
                m.tree.len()
            );
            if let Some(l) = last_tick
                && m.tick <= l
            {
                bail!("status tick {} after {l}", m.tick);
            }
            last_tick = Some(m.tick);
            if let (Some(p), false) = (&places, asked) {
                let req = TaskRequest {
                    id: 1,
                    places: p.clone(),
                };
                tasks.put(serde_json::to_vec(&req)?).wait().map_err(zerr)?;
                asked = true;
            }
        }
        while let Ok(Some(a)) = acks.try_recv() {
            let a: TaskAck = serde_json::from_slice(&a.payload().to_bytes())?;
            println!(
                "tasks ack id={} accepted={} reason={:?}",
                a.id, a.accepted, a.reason
            );
            ack = Some(a);
        }
    }
    lat.sort_by(f64::total_cmp);
    let q = |f: f64| {
        lat.get(((lat.len() as f64 - 1.0) * f).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    println!(
        "received {} statuses; latency from the controller's publication: median {:.0} us, p99 {:.0} us, max {:.0} us",
        lat.len(),
        q(0.5),
        q(0.99),
        q(1.0)
    );
    if lat.is_empty() {
        bail!("no status received through Zenoh");
    }
    if places.is_some() && !ack.as_ref().is_some_and(|a| a.accepted) {
        bail!("the task places were not accepted: {ack:?}");
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    dcm_daemon::main("dcm-gateway", || match &args.cmd {
        Cmd::Serve {
            site,
            listen,
            connect,
            telemetry_hz,
        } => serve(site, listen, connect, *telemetry_hz),
        Cmd::Remote {
            connect,
            prefix,
            watch_s,
            set_tasks,
        } => remote(connect, prefix, *watch_s, set_tasks.as_deref()),
    })
}
