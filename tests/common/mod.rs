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
