//! Helpers shared by the end-to-end tests.

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The workspace root.
pub const ROOT: &str = env!("CARGO_MANIFEST_DIR");

static BUILT: OnceLock<Result<PathBuf, String>> = OnceLock::new();

/// Builds `packages` with this test's profile (once per test binary) and returns the folder
/// of their binaries (target/<profile>, the parent of this test's deps folder).
pub fn built_bins(packages: &[&str]) -> PathBuf {
    BUILT
        .get_or_init(|| {
            let exe = std::env::current_exe().map_err(|e| e.to_string())?;
            // target/<profile>/deps/<test>-<hash>
            let dir = exe
                .parent()
                .and_then(Path::parent)
                .ok_or("no target dir")?
                .to_path_buf();
            let mut cmd = Command::new(env!("CARGO"));
            cmd.arg("build").current_dir(ROOT);
            if dir.file_name().is_some_and(|n| n == "release") {
                cmd.arg("--release");
            }
            for p in packages {
                cmd.args(["-p", p]);
            }
            let st = cmd.status().map_err(|e| e.to_string())?;
            if !st.success() {
                return Err(format!("cargo build failed: {st}"));
            }
            Ok(dir)
        })
        .clone()
        .expect("building the binaries")
}

/// `len` consecutive free UDP ports on 127.0.0.1; `salt` separates the blocks one test asks
/// for (several tests run at once in one process).
#[allow(dead_code)]
pub fn free_udp_block(len: u16, salt: u32) -> u16 {
    for k in 0..400u32 {
        let base = 20000 + ((std::process::id() * 13 + salt * 977 + k * 101) % 30000) as u16;
        let ok = (0..len).all(|i| UdpSocket::bind(("127.0.0.1", base + i)).is_ok());
        if ok {
            return base;
        }
    }
    panic!("no free UDP port block");
}

/// The site file of a loopback test stack: the shipped scenario and world, state in
/// `dir`/state, `n` robots at 127.0.0.1:`robot_port` + i, the bridge listening on `bridge`.
/// Callers append their own sections.
#[allow(dead_code)]
pub fn loopback_site(
    name: &str,
    dir: &Path,
    prefix: &str,
    robot_port: u16,
    n: usize,
    bridge: SocketAddr,
) -> String {
    let mut site = format!(
        "name = \"{name}\"\nscenario = \"{ROOT}/config/paper-5.toml\"\nworld = \"{ROOT}/data/dcm-rssi\"\nstate_dir = \"{}\"\nipc_prefix = \"{prefix}\"\n",
        dir.join("state").display()
    );
    for i in 0..n {
        site.push_str(&format!(
            "[[robots]]\nid = {i}\naddr = \"127.0.0.1:{}\"\n",
            robot_port + i as u16
        ));
    }
    site.push_str(&format!("[bridge]\nlisten = \"{bridge}\"\n"));
    site
}

/// Provisions keys for robots `0..n` in the site's default key folder, `dir`/state/keys
/// (as `dcm-stack run` does), and returns that folder.
#[allow(dead_code)]
pub fn provision_keys(dir: &Path, n: usize) -> PathBuf {
    let key_dir = dir.join("state/keys");
    let ids: Vec<u16> = (0..n as u16).collect();
    dcm_keys::provision(&key_dir, &ids, false).unwrap();
    key_dir
}

/// The append-mode log file `dir`/`name`.log of one process.
#[allow(dead_code)]
pub fn log_file(dir: &Path, name: &str) -> std::fs::File {
    std::fs::File::options()
        .create(true)
        .append(true)
        .open(dir.join(format!("{name}.log")))
        .unwrap()
}

/// The arguments of a `dcm-fleet` of the shipped scenario and world on loopback: robots on
/// 127.0.0.1:`base_port` + i, the base at `base`, ground truth recorded in `dir`/fleet, keys
/// from `key_dir`.
#[allow(dead_code)]
pub fn fleet_args(base: &str, base_port: u16, dir: &Path, key_dir: &Path) -> Vec<String> {
    vec![
        "--base".into(),
        base.to_string(),
        "--scenario".into(),
        format!("{ROOT}/config/paper-5.toml"),
        "--world".into(),
        format!("{ROOT}/data/dcm-rssi"),
        "--bind-ip".into(),
        "127.0.0.1".into(),
        "--base-port".into(),
        base_port.to_string(),
        "--record".into(),
        dir.join("fleet").display().to_string(),
        "--key-dir".into(),
        key_dir.display().to_string(),
    ]
}

/// Kills and reaps its processes when dropped (a failing test leaves none behind).
#[allow(dead_code)]
pub struct Reap(pub Vec<dcm_bench::stack::Proc>);

impl Drop for Reap {
    fn drop(&mut self) {
        for p in self.0.iter_mut() {
            let _ = p.child.kill();
            let _ = p.child.wait();
        }
    }
}

/// A free TCP port on loopback (bound and released).
#[allow(dead_code)]
pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap()
}

/// A Foxglove WebSocket client of the live view on `port`: subscribes to `/robots` and returns
/// its messages (log time, poses) until `want` of them hold `n` robots or `timeout` passes.
/// Checks that the live view carries no model snapshots.
#[allow(dead_code)]
pub fn live_poses(
    port: u16,
    n: usize,
    want: usize,
    timeout: std::time::Duration,
) -> Vec<(u64, dcm_record::foxglove::messages::PosesInFrame)> {
    use dcm_record::foxglove::Decode;
    use dcm_record::foxglove::messages::PosesInFrame;
    use dcm_record::topics;
    use tungstenite::client::IntoClientRequest;
    use tungstenite::{Message, http::HeaderValue};
    let t0 = std::time::Instant::now();
    let mut ws = loop {
        let mut req = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .unwrap();
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static("foxglove.sdk.v1"),
        );
        match tungstenite::connect(req) {
            Ok((ws, _)) => break ws,
            Err(_) if t0.elapsed() < timeout => {
                std::thread::sleep(std::time::Duration::from_millis(100))
            }
            Err(e) => panic!("no live view on port {port}: {e}"),
        }
    };
    let mut robots_channel = None;
    let mut out = vec![];
    while out
        .iter()
        .filter(|(_, p): &&(u64, PosesInFrame)| p.poses.len() == n)
        .count()
        < want
        && t0.elapsed() < timeout
    {
        match ws.read().unwrap() {
            Message::Text(t) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    for ch in v["channels"].as_array().unwrap() {
                        assert_ne!(
                            ch["topic"],
                            topics::MODEL,
                            "the live view carries no snapshots"
                        );
                        if ch["topic"] == topics::ROBOTS {
                            assert_eq!(ch["schemaName"], "foxglove.PosesInFrame");
                            robots_channel = ch["id"].as_u64();
                        }
                    }
                    if let Some(id) = robots_channel {
                        let sub = format!(
                            r#"{{"op":"subscribe","subscriptions":[{{"id":7,"channelId":{id}}}]}}"#
                        );
                        ws.send(Message::Text(sub.into())).unwrap();
                    }
                }
            }
            Message::Binary(b) if b.first() == Some(&1) && b.len() >= 13 => {
                assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                out.push((t, PosesInFrame::decode(&b[13..]).unwrap()));
            }
            _ => {}
        }
    }
    out
}
