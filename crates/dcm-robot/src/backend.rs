//! The motor/sensor interface a robot client drives.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use dcm_wire::PeerRssi;

/// A failed hardware or simulator call.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// A libkhepera call returned an error code.
    #[error("{call} failed with code {code}")]
    Hardware {
        /// The C function.
        call: &'static str,
        /// Its return value.
        code: i32,
    },
    /// The backend could not be opened.
    #[error("backend initialisation failed: {0}")]
    Init(String),
    /// An external tool (e.g. `iw`) failed.
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    /// A [`SharedBackend`] lock was poisoned by a panicking holder.
    #[error("shared backend lock poisoned")]
    Poisoned,
}

/// Odometry and measured wheel speeds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Odometry {
    /// x in the odometry frame, metres.
    pub x_m: f64,
    /// y in the odometry frame, metres.
    pub y_m: f64,
    /// Heading, radians, in (-pi, pi].
    pub theta_rad: f64,
    /// Measured left wheel speed, Khepera units (0.6781 mm/s).
    pub left_speed: i16,
    /// Measured right wheel speed, Khepera units.
    pub right_speed: i16,
}

/// What the robot loop needs from the hardware (or a simulator).
pub trait RobotBackend {
    /// Sets both wheel speeds, Khepera units (1 unit = 0.6781 mm/s).
    fn set_wheel_speeds(&mut self, left: i16, right: i16) -> Result<(), BackendError>;
    /// Stops both motors.
    fn stop(&mut self) -> Result<(), BackendError>;
    /// Current odometry and measured wheel speeds.
    fn read_odometry(&mut self) -> Result<Odometry, BackendError>;
    /// Replaces the contents of `out` with the current per-peer RSSI readings.
    fn read_peer_rssi(&mut self, out: &mut Vec<PeerRssi>) -> Result<(), BackendError>;
    /// Battery voltage in mV, if the backend measures it.
    fn read_battery_mv(&mut self) -> Result<Option<u16>, BackendError> {
        Ok(None)
    }
    /// Called once per loop iteration with the loop's monotonic clock (time since the loop
    /// started). Hardware ignores it; [`crate::SimBackend`] integrates its kinematics up to `now`.
    fn advance(&mut self, now: Duration) -> Result<(), BackendError> {
        let _ = now;
        Ok(())
    }
}

/// A backend shared between the robot loop and an observer (tests, a simulated fleet).
/// Every call locks the mutex; a poisoned lock yields [`BackendError::Poisoned`].
#[derive(Debug, Default)]
pub struct SharedBackend<B> {
    inner: Arc<Mutex<B>>,
}

impl<B> Clone for SharedBackend<B> {
    fn clone(&self) -> Self {
        Self {
            inner: Arc::clone(&self.inner),
        }
    }
}

impl<B> SharedBackend<B> {
    /// Wraps `backend`.
    pub fn new(backend: B) -> Self {
        Self {
            inner: Arc::new(Mutex::new(backend)),
        }
    }

    /// Runs `f` with the backend locked.
    pub fn with<R>(&self, f: impl FnOnce(&mut B) -> R) -> Result<R, BackendError> {
        let mut guard = self.lock()?;
        Ok(f(&mut guard))
    }

    fn lock(&self) -> Result<MutexGuard<'_, B>, BackendError> {
        self.inner.lock().map_err(|_| BackendError::Poisoned)
    }
}

impl<B: RobotBackend> RobotBackend for SharedBackend<B> {
    fn set_wheel_speeds(&mut self, left: i16, right: i16) -> Result<(), BackendError> {
        self.lock()?.set_wheel_speeds(left, right)
    }
    fn stop(&mut self) -> Result<(), BackendError> {
        self.lock()?.stop()
    }
    fn read_odometry(&mut self) -> Result<Odometry, BackendError> {
        self.lock()?.read_odometry()
    }
    fn read_peer_rssi(&mut self, out: &mut Vec<PeerRssi>) -> Result<(), BackendError> {
        self.lock()?.read_peer_rssi(out)
    }
    fn read_battery_mv(&mut self) -> Result<Option<u16>, BackendError> {
        self.lock()?.read_battery_mv()
    }
    fn advance(&mut self, now: Duration) -> Result<(), BackendError> {
        self.lock()?.advance(now)
    }
}
