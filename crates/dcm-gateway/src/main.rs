//! `dcm-gateway`: the stack beyond one machine, over Zenoh.
//!
//! * `dcm-gateway serve --site S`: on the base station. Subscribes to the controller's status
//!   and the robots' states (iceoryx2, like `dcm-monitor`: never on the controller's loop) and
//!   publishes them on Zenoh (`dcm/<ipc_prefix>/status`, `.../telemetry`, `.../readings`,
//!   `.../tasks/places`, JSON: [`dcm_gateway::wire`]); takes task places from
//!   `dcm/<ipc_prefix>/tasks/set` only when signed with the operator's key
//!   ([`dcm_gateway::operator`]), checks them (one finite place per robot) and publishes them
//!   on the stack's task places service (single writer, held only while publishing, like
//!   `dcm-stack set-tasks`), answering on `.../tasks/ack`. It never opens the commands
//!   service: the robots' command path stays on the base station.
//! * `dcm-gateway remote --connect tcp/HOST:PORT --prefix P`: on another host. Watches the
//!   status through Zenoh only, prints each tick and its latency from the controller's
//!   publication (same host: one clock), and optionally sets task places
//!   (`--set-tasks ... --operator-key FILE`).

use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use clap::{Parser, Subcommand};
use dcm_config::Site;
use dcm_daemon::Lifecycle;
use dcm_gateway::operator::{self, OperatorAuth};
use dcm_gateway::wire::{self, RemoteStatus, TaskAck, TaskRequest};
use dcm_gateway::{key, session};
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{ControllerStatus, Message, RobotStates, RssiBatch, TaskPlaces, monotonic_ns};
use dcm_record::topics::{Readings, Tasks};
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
        /// The operator's key (`dcm-keys operator`); default `<key_dir>/operator.key`.
        /// Without one, every task request is refused.
        #[arg(long)]
        operator_key: Option<PathBuf>,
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
        /// The operator's key file (mode 0600) that signs the task request.
        #[arg(long)]
        operator_key: Option<PathBuf>,
        /// Send the task request unsigned (it is refused: for checking a gateway).
        #[arg(long)]
        unsigned: bool,
    },
}

/// The last accepted operator counter, kept across the gateway's restarts (0 if none).
fn load_counter(path: &Path) -> u64 {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or(0)
}

fn store_counter(path: &Path, c: u64) {
    let r = path
        .parent()
        .map_or(Ok(()), std::fs::create_dir_all)
        .and_then(|()| std::fs::write(path, format!("{c}\n")));
    if let Err(e) = r {
        tracing::warn!(
            "{}: {e} (the replay floor is kept in memory only)",
            path.display()
        );
    }
}

fn serve(
    site: &Path,
    listen: &[String],
    connect: &[String],
    hz: f64,
    operator_key: Option<&Path>,
) -> Result<()> {
    let site = Site::load(site).context("loading the site")?;
    let prefix = &site.config.ipc_prefix;
    let n = site.config.robots.len();
    let key_path = operator_key.map_or_else(
        || dcm_keys::operator_key_path(&dcm_keys::site_key_dir(&site)),
        Path::to_path_buf,
    );
    let op_key = match dcm_keys::load_key(&key_path) {
        Ok(k) => Some(k),
        Err(e) if operator_key.is_some() => return Err(e).context("the operator key"),
        Err(e) => {
            tracing::warn!("no operator key ({e}): every task request will be refused");
            None
        }
    };
    let counter_path = site.config.state_dir.join("gateway/operator.counter");
    let mut auth = OperatorAuth::new(prefix, op_key, load_counter(&counter_path));
    let z = session(listen, connect)?;
    let zerr = |e: zenoh::Error| anyhow!("zenoh: {e}");
    let publisher =
        |leaf: &str| -> Result<_> { z.declare_publisher(key(prefix, leaf)?).wait().map_err(zerr) };
    let status_pub = publisher(wire::STATUS)?;
    let telemetry_pub = publisher(wire::TELEMETRY)?;
    let readings_pub = publisher(wire::READINGS)?;
    let places_pub = publisher(wire::TASK_PLACES)?;
    let ack_pub = publisher(wire::TASKS_ACK)?;
    let tasks_sub = z
        .declare_subscriber(key(prefix, wire::TASKS_SET)?)
        .wait()
        .map_err(zerr)?;
    let node = DcmNode::new("dcm-gateway", prefix)?;
    let mut status = node.inbox::<ControllerStatus>()?;
    let mut rssi = node.inbox::<RssiBatch>()?;
    let mut states = node.latest::<RobotStates>()?;
    let mut places_in = node.latest::<TaskPlaces>()?;
    let mut places_seq = None;
    let mut telemetry_seq = None;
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
            let ok = RemoteStatus::of(s)
                .and_then(|msg| serde_json::to_vec(&msg).ok())
                .is_some_and(|b| status_pub.put(b).wait().is_ok());
            if ok {
                sent += 1;
            } else {
                bad += 1;
            }
        })?;
        got += d.accepted;
        let d = rssi.drain(64, |m| {
            let Ok(msg) = Readings::of_batch(m) else {
                return;
            };
            if let Ok(b) = serde_json::to_vec(&msg) {
                let _ = readings_pub.put(b).wait();
            }
        })?;
        got += d.accepted;
        if places_in.poll()?
            && let Some(p) = places_in.get()
            && places_seq != Some(p.header().seq)
            && let Ok(places) = p.as_slice()
        {
            places_seq = Some(p.header().seq);
            let msg = Tasks {
                t_ns: p.header().stamp_ns,
                places: places.to_vec(),
            };
            if let Ok(b) = serde_json::to_vec(&msg) {
                let _ = places_pub.put(b).wait();
            }
        }
        if Instant::now() >= next_telemetry {
            next_telemetry += period;
            // Only a state not sent before: when the bridge is slower than the telemetry
            // rate, the latest sample is still the one already sent.
            states.poll()?;
            if let Some(s) = states.get()
                && telemetry_seq != Some(s.header().seq)
                && let Ok(robots) = s.as_slice()
            {
                telemetry_seq = Some(s.header().seq);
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
            let checked = auth.check(&bytes);
            if let Err((id, why)) = &checked {
                let c = auth.refused();
                tracing::warn!(
                    "task request {id} refused: {why} (refused so far: {} unsigned, {} bad tag, {} replayed, {} no key, {} bad body)",
                    c.unsigned,
                    c.bad_tag,
                    c.replayed,
                    c.no_key,
                    c.body
                );
            } else {
                store_counter(&counter_path, auth.last());
            }
            let (id, result) = match checked {
                Err((id, why)) => (id, Err(why.to_string())),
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

/// The remote's counter: Unix time in us (grows across runs while the clock does).
fn unix_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
}

struct RemoteArgs<'a> {
    connect: &'a [String],
    prefix: &'a str,
    watch_s: f64,
    set_tasks: Option<&'a str>,
    operator_key: Option<&'a Path>,
    unsigned: bool,
}

fn remote(a: &RemoteArgs<'_>) -> Result<()> {
    let RemoteArgs {
        connect,
        prefix,
        watch_s,
        set_tasks,
        ..
    } = *a;
    let op_key = match (a.operator_key, a.unsigned, set_tasks) {
        (Some(p), false, _) => Some(dcm_keys::load_key(p).context("the operator key")?),
        (None, false, Some(_)) => bail!("--set-tasks needs --operator-key FILE (or --unsigned)"),
        _ => None,
    };
    let z = session(&[], connect)?;
    let zerr = |e: zenoh::Error| anyhow!("zenoh: {e}");
    let status = z
        .declare_subscriber(key(prefix, wire::STATUS)?)
        .wait()
        .map_err(zerr)?;
    let acks = z
        .declare_subscriber(key(prefix, wire::TASKS_ACK)?)
        .wait()
        .map_err(zerr)?;
    let tasks = z
        .declare_publisher(key(prefix, wire::TASKS_SET)?)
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
                let payload = match &op_key {
                    Some(k) => serde_json::to_vec(&operator::sign(k, prefix, unix_us(), &req))?,
                    None => serde_json::to_vec(&req)?,
                };
                tasks.put(payload).wait().map_err(zerr)?;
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
            operator_key,
        } => serve(
            site,
            listen,
            connect,
            *telemetry_hz,
            operator_key.as_deref(),
        ),
        Cmd::Remote {
            connect,
            prefix,
            watch_s,
            set_tasks,
            operator_key,
            unsigned,
        } => remote(&RemoteArgs {
            connect,
            prefix,
            watch_s: *watch_s,
            set_tasks: set_tasks.as_deref(),
            operator_key: operator_key.as_deref(),
            unsigned: *unsigned,
        }),
    })
}
