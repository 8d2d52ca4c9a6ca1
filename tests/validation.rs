//! The one validator, end to end: every daemon's `--check-config` (dcm-controller,
//! dcm-ingest, dcm-bridge, and dcm-fleet on the scenario) on each bad configuration that was
//! measured to pass before, asserting a non-zero exit and a message naming the key; and
//! "ok" with exit 0 on the shipped site.
//!
//! The bridge links no world code (no map, no truth), so the three cases that need the map
//! or the truth (a start inside an obstacle, outside the map, a disconnected team) are checked
//! by the controller, ingest and the fleet; the bridge checks every other case.

mod common;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::ROOT;

/// Builds the four binaries with this test's profile and returns their folder.
fn bins() -> PathBuf {
    common::built_bins(&["dcm-ingest", "dcm-controller", "dcm-bridge", "dcm-fleet"])
}

const SITE_DAEMONS: [&str; 3] = ["dcm-controller", "dcm-ingest", "dcm-bridge"];

fn shipped(name: &str) -> String {
    std::fs::read_to_string(Path::new(ROOT).join("config").join(name)).expect("shipped config")
}

/// A temp folder with `site.toml` and `scenario.toml`: the shipped ones with `edit` applied.
struct Case {
    dir: PathBuf,
}

impl Case {
    fn new(
        tag: &str,
        site_edit: &dyn Fn(String) -> String,
        scen_edit: &dyn Fn(String) -> String,
    ) -> Case {
        let dir = std::env::temp_dir().join(format!("dcm-validation-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        let world = Path::new(ROOT).join("data/dcm-rssi");
        let site = shipped("site.toml")
            .replace(
                "scenario = \"paper-5.toml\"",
                "scenario = \"scenario.toml\"",
            )
            .replace(
                "world = \"../data/dcm-rssi\"",
                &format!("world = {:?}", world.display().to_string()),
            )
            .replace(
                "state_dir = \"../results/stack/state\"",
                &format!("state_dir = {:?}", dir.join("state").display().to_string()),
            );
        std::fs::write(dir.join("site.toml"), site_edit(site)).expect("write site");
        std::fs::write(
            dir.join("scenario.toml"),
            scen_edit(shipped("paper-5.toml")),
        )
        .expect("write scenario");
        Case { dir }
    }

    fn site(&self) -> PathBuf {
        self.dir.join("site.toml")
    }

    fn run(&self, daemon: &str) -> Output {
        let mut cmd = Command::new(bins().join(daemon));
        if daemon == "dcm-fleet" {
            let world = std::fs::read_to_string(self.site())
                .ok()
                .and_then(|s| {
                    s.lines().find_map(|l| {
                        l.strip_prefix("world = ")
                            .map(|w| w.trim_matches('"').to_string())
                    })
                })
                .unwrap_or_default();
            cmd.arg("--scenario")
                .arg(self.dir.join("scenario.toml"))
                .arg("--world")
                .arg(world);
        } else {
            cmd.arg("--site").arg(self.site());
        }
        cmd.arg("--check-config")
            .env("RUST_LOG", "error")
            .output()
            .expect("run the daemon")
    }
}

impl Drop for Case {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Asserts that every daemon of `daemons` refuses `case` naming `key`.
fn refuses(case: &Case, daemons: &[&str], key: &str) {
    for d in daemons {
        let o = case.run(d);
        let t = text(&o);
        assert!(
            !o.status.success(),
            "{d} accepted a bad config ({key}): {t}"
        );
        assert!(
            t.contains(&format!("`{key}`")),
            "{d}: the message does not name `{key}`: {t}"
        );
        assert!(!t.contains("panicked"), "{d} panicked: {t}");
    }
}

fn all_with_fleet() -> Vec<&'static str> {
    let mut v = SITE_DAEMONS.to_vec();
    v.push("dcm-fleet");
    v
}

fn same(s: String) -> String {
    s
}

#[test]
fn every_daemon_says_ok_to_the_shipped_config() {
    let case = Case::new("ok", &same, &same);
    for d in all_with_fleet() {
        let o = case.run(d);
        let t = text(&o);
        assert!(o.status.success(), "{d}: {t}");
        assert!(t.to_lowercase().contains("ok"), "{d}: {t}");
    }
}

#[test]
fn scenario_errors_that_need_no_world_are_refused_by_every_daemon() {
    let cases: [(&str, &str, &str, &str); 4] = [
        // Starts 0.07 m apart (R_s = 0.28 m).
        (
            "close",
            "start = [-1.80, 0.23]",
            "start = [-2.31, 0.23]",
            "robots[1].start",
        ),
        (
            "nan",
            "start = [-2.31, 0.16]",
            "start = [nan, 0.16]",
            "robots[0].start",
        ),
        ("eps-nan", "eps = -25.0", "eps = nan", "data.eps"),
        ("psi-above-eps", "psi = -30.0", "psi = -20.0", "data.psi"),
    ];
    for (tag, from, to, key) in cases {
        let case = Case::new(tag, &same, &|s: String| {
            assert!(s.contains(from), "{from}");
            s.replace(from, to)
        });
        refuses(&case, &all_with_fleet(), key);
    }
}

#[test]
fn scenario_errors_against_the_world_are_refused_by_the_daemons_with_the_world() {
    let world_daemons = ["dcm-controller", "dcm-ingest", "dcm-fleet"];
    let cases: [(&str, &str, &str, &str); 3] = [
        // An occupied cell of the shipped map.
        (
            "obstacle",
            "start = [-2.31, 0.16]",
            "start = [-1.525, 3.275]",
            "robots[0].start",
        ),
        (
            "outside",
            "start = [-2.31, 0.16]",
            "start = [6.0, 0.16]",
            "robots[0].start",
        ),
        // Free, but ~4 m from the rest of the team: not strongly connected.
        (
            "disconnected",
            "start = [-2.43, 0.77]",
            "start = [-3.90, 3.60]",
            "robots",
        ),
    ];
    for (tag, from, to, key) in cases {
        let case = Case::new(tag, &same, &|s: String| {
            assert!(s.contains(from), "{from}");
            s.replace(from, to)
        });
        refuses(&case, &world_daemons, key);
    }
}

#[test]
fn site_errors_are_refused_by_every_site_daemon() {
    let cases: [(&str, &str, &str, &str); 5] = [
        (
            "history",
            "pose_history = 256",
            "pose_history = 100000000000",
            "ingest.pose_history",
        ),
        (
            "validity",
            "max_state_age_ms = 200\ncommand_validity_ms = 250",
            "max_state_age_ms = 200\ncommand_validity_ms = 4000000000",
            "controller.command_validity_ms",
        ),
        (
            "state-age",
            "max_state_age_ms = 200",
            "max_state_age_ms = 3600000",
            "controller.max_state_age_ms",
        ),
        (
            "state-dir",
            "state_dir = ",
            "state_dir = \"/etc/hostname\"\n#",
            "state_dir",
        ),
        (
            "world",
            "world = ",
            "world = \"/nonexistent/dcm-world\"\n#",
            "world",
        ),
    ];
    for (tag, from, to, key) in cases {
        let case = Case::new(
            tag,
            &|s: String| {
                assert!(s.contains(from), "{from}");
                s.replacen(from, to, 1)
            },
            &same,
        );
        refuses(&case, &SITE_DAEMONS, key);
    }
    // The exact message of the issue.
    let case = Case::new(
        "state-age-msg",
        &|s: String| s.replace("max_state_age_ms = 200", "max_state_age_ms = 3600000"),
        &same,
    );
    let t = text(&case.run("dcm-controller"));
    assert!(
        t.contains("site.toml: `controller.max_state_age_ms`: 3600000 exceeds the bound 5000"),
        "{t}"
    );
}

#[test]
fn the_fleet_refuses_a_nonexistent_world() {
    let case = Case::new(
        "fleet-world",
        &|s: String| s.replacen("world = ", "world = \"/nonexistent/w\"\n#", 1),
        &same,
    );
    let o = case.run("dcm-fleet");
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("`world`"), "{t}");
}
