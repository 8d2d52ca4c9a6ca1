//! Helpers shared by the end-to-end tests.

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
