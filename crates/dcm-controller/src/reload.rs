//! SIGHUP: re-read the site file on a helper thread (file I/O and parsing never run on the
//! hard loop) and hand the loop what is safe to change at run time — the task places and
//! the task gain `task.gain` — as one fixed-size message. Everything else that changed is
//! logged as "needs a restart" and ignored.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

use dcm_config::Site;
use dcm_daemon::Lifecycle;
use dcm_msgs::MAX_ROBOTS;

use crate::error::ControllerError;

/// How often the helper thread looks at the SIGHUP flag.
pub const RELOAD_POLL: Duration = Duration::from_millis(100);

/// What the loop applies on a reload (fixed size: the loop receives it without allocating).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reload {
    goals: [[f64; 2]; MAX_ROBOTS],
    count: usize,
    /// The task gain k.
    pub gain: f64,
}

impl Reload {
    /// The new task places (team order).
    pub fn goals(&self) -> &[[f64; 2]] {
        &self.goals[..self.count.min(MAX_ROBOTS)]
    }
}

/// A checked reload and the changed keys it cannot apply.
#[derive(Debug, Clone, PartialEq)]
pub struct ReloadPlan {
    /// What the loop applies.
    pub reload: Reload,
    /// Keys that changed but need a restart.
    pub needs_restart: Vec<&'static str>,
}

/// Compares the running site with a freshly loaded one.
pub fn plan_reload(running: &Site, new: &Site) -> Result<ReloadPlan, ControllerError> {
    let n = running.config.robots.len();
    if new.config.robots.len() != n || new.scenario.robots.len() != n {
        return Err(ControllerError::invalid(
            "robots",
            "the team size changed; that needs a restart",
        ));
    }
    let gain = new.scenario.task.gain;
    if !(gain.is_finite() && gain > 0.0) {
        return Err(ControllerError::invalid(
            "scenario task.gain",
            "must be a finite number > 0",
        ));
    }
    let mut goals = [[0.0; 2]; MAX_ROBOTS];
    for (i, (g, r)) in goals.iter_mut().zip(&new.scenario.robots).enumerate() {
        if !(r.goal[0].is_finite() && r.goal[1].is_finite()) {
            return Err(ControllerError::invalid(
                format!("scenario robots[{i}].goal"),
                "not finite",
            ));
        }
        *g = r.goal;
    }
    let (a, b) = (&running.config, &new.config);
    let (s, t) = (&running.scenario, &new.scenario);
    let mut needs_restart = Vec::new();
    for (changed, key) in [
        (a.robots != b.robots, "robots"),
        (a.controller != b.controller, "controller"),
        (a.ipc_prefix != b.ipc_prefix, "ipc_prefix"),
        (a.world != b.world, "world"),
        (a.scenario != b.scenario, "scenario (file)"),
        (s.method != t.method, "scenario method"),
        (s.control != t.control, "scenario control"),
        (s.data != t.data, "scenario data"),
        (s.gp != t.gp, "scenario gp"),
        (s.barrier != t.barrier, "scenario barrier"),
        (s.mccst != t.mccst, "scenario mccst"),
        (s.obstacles != t.obstacles, "scenario obstacles"),
        (s.task.warmup_s != t.task.warmup_s, "scenario task.warmup_s"),
        (
            s.task.warmup_still != t.task.warmup_still,
            "scenario task.warmup_still",
        ),
    ] {
        if changed {
            needs_restart.push(key);
        }
    }
    Ok(ReloadPlan {
        reload: Reload {
            goals,
            count: n,
            gain,
        },
        needs_restart,
    })
}

/// Starts the helper thread: on each reload request of `life` (SIGHUP with the daemon's
/// [`dcm_daemon::Signals`]) it loads `path`, plans the reload against `running` and sends it
/// to the loop. It ends once `life` asks for shutdown.
pub fn spawn_reloader<L: Lifecycle + Send + 'static>(
    path: PathBuf,
    running: Site,
    life: L,
) -> Result<(Receiver<Reload>, JoinHandle<()>), ControllerError> {
    let (tx, rx) = sync_channel::<Reload>(4);
    let handle = std::thread::Builder::new()
        .name("dcm-reload".into())
        .spawn(move || {
            while !life.shutdown_requested() {
                std::thread::sleep(RELOAD_POLL);
                if !life.take_reload() {
                    continue;
                }
                tracing::info!("SIGHUP: reloading {}", path.display());
                let plan = Site::load(&path)
                    .map_err(ControllerError::from)
                    .and_then(|new| plan_reload(&running, &new));
                match plan {
                    Ok(plan) => {
                        if !plan.needs_restart.is_empty() {
                            tracing::warn!(
                                "reload: changed but not applied until a restart: {}",
                                plan.needs_restart.join(", ")
                            );
                        }
                        tracing::info!(
                            "reload: applying task places and task.gain = {}",
                            plan.reload.gain
                        );
                        match tx.try_send(plan.reload) {
                            Ok(()) => {}
                            Err(TrySendError::Full(_)) => {
                                tracing::warn!("reload: the loop has not taken the previous ones")
                            }
                            Err(TrySendError::Disconnected(_)) => break,
                        }
                    }
                    Err(e) => tracing::error!("reload refused, keeping the running values: {e}"),
                }
            }
        })
        .map_err(|source| ControllerError::Thread {
            name: "dcm-reload",
            source,
        })?;
    Ok((rx, handle))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn site() -> Site {
        Site::load(&PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/site.toml"
        )))
        .unwrap()
    }

    #[test]
    fn safe_keys_are_applied_and_the_rest_is_reported() {
        let running = site();
        let mut new = running.clone();
        new.scenario.task.gain = 0.5;
        new.scenario.robots[1].goal = [-2.0, 3.0];
        let plan = plan_reload(&running, &new).unwrap();
        assert!(plan.needs_restart.is_empty());
        assert_eq!(plan.reload.gain, 0.5);
        assert_eq!(plan.reload.goals().len(), running.config.robots.len());
        assert_eq!(plan.reload.goals()[1], [-2.0, 3.0]);
        assert_eq!(plan.reload.goals()[0], running.scenario.robots[0].goal);

        new.scenario.control.alpha = 0.3;
        new.config.controller.rate_hz = 10.0;
        let plan = plan_reload(&running, &new).unwrap();
        assert_eq!(plan.needs_restart, vec!["controller", "scenario control"]);

        let mut bad = running.clone();
        bad.scenario.task.gain = -1.0;
        assert!(plan_reload(&running, &bad).is_err());
        let mut fewer = running.clone();
        fewer.config.robots.pop();
        fewer.scenario.robots.pop();
        let e = plan_reload(&running, &fewer).unwrap_err();
        assert!(e.to_string().contains("robots"), "{e}");
    }
}
