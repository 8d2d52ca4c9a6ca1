//! Scenario files against the shipped world: the shipped scenario validates; a start inside
//! an obstacle, colliding starts, a start that is not strongly connected and an unknown key
//! are each rejected with an error naming the key.

use dcm_world::scenario::{Scenario, ScenarioExt, strongly_connected};
use dcm_world::{SmoothConfig, SmoothTruth, World, default_world_dir};
use std::path::PathBuf;

fn shipped() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/paper-5.toml"
    ))
}

fn setup() -> (World, SmoothTruth, String) {
    let w = World::load(&default_world_dir()).unwrap();
    let t = SmoothTruth::new(&w.dataset, &w.map, SmoothConfig::default()).unwrap();
    let text = std::fs::read_to_string(shipped()).unwrap();
    (w, t, text)
}

fn with_start(text: &str, k: usize, p: [f64; 2]) -> String {
    let mut seen = 0;
    text.lines()
        .map(|l| {
            if l.starts_with("start = ") {
                seen += 1;
                if seen == k + 1 {
                    return format!("start = [{:.3}, {:.3}]", p[0], p[1]);
                }
            }
            l.to_string()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn shipped_scenario_is_valid_and_connected() {
    let (w, t, text) = setup();
    let s = Scenario::parse("paper-5.toml", &text).unwrap();
    s.validate(&w.map, &t).unwrap();
    assert!(strongly_connected(&s.starts(), &t, s.data.eps));
}

#[test]
fn invalid_scenarios_name_the_problem() {
    let (w, t, text) = setup();
    // Inside the lower-left box obstacle (x < -3.7, -0.45 < y < 0.25).
    let s = Scenario::parse("t", &with_start(&text, 2, [-4.3, -0.1])).unwrap();
    let e = s.validate(&w.map, &t).unwrap_err().to_string();
    assert!(
        e.contains("robots[2].start") && e.contains("obstacle"),
        "{e}"
    );
    // Two starts 10 cm apart.
    let s0 = Scenario::parse("t", &text).unwrap().starts()[0];
    let s = Scenario::parse("t", &with_start(&text, 1, [s0.x + 0.1, s0.y])).unwrap();
    let e = s.validate(&w.map, &t).unwrap_err().to_string();
    assert!(e.contains("robots[1].start") && e.contains("R_s"), "{e}");
    // One robot far from the rest: not strongly connected.
    let s = Scenario::parse("t", &with_start(&text, 4, [-3.9, 3.9])).unwrap();
    let e = s.validate(&w.map, &t).unwrap_err().to_string();
    assert!(e.contains("not strongly connected"), "{e}");
    // An unknown key.
    let e = Scenario::parse("t.toml", &text.replace("[gp]", "[gp]\nlenght = 0.3"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("lenght"), "{e}");
}
