//! The real Khepera IV through K-Team's libkhepera (feature `libkhepera`, robot only).

use std::ffi::{CString, c_char, c_int};
use std::ptr::NonNull;
use std::time::Duration;

use dcm_wire::PeerRssi;

use dcm_robot_model::{KheperaIv, RobotModel};

use crate::backend::{BackendError, Odometry, RobotBackend};
use crate::iw::{IwRssiReader, PeerMap};
use crate::odometry::EncoderOdometry;

/// Opaque `knet_dev_t`.
#[repr(C)]
struct KnetDev {
    _private: [u8; 0],
}

/// `KNET_BUS_I2C` from `knet.h`.
const KNET_BUS_I2C: c_int = 0;
/// `kh4RegIdle` from `kb_khepera4.h`.
const KH4_REG_IDLE: c_int = 0;
/// `kh4RegSpeed` from `kb_khepera4.h`.
const KH4_REG_SPEED: c_int = 1;

#[link(name = "khepera")]
unsafe extern "C" {
    fn kb_init(argc: c_int, argv: *mut *mut c_char) -> c_int;
    fn knet_open(
        name: *const c_char,
        bus: c_int,
        argc: c_int,
        argv: *mut *mut c_char,
    ) -> *mut KnetDev;
    fn kh4_SetMode(mode: c_int, dev: *mut KnetDev) -> c_int;
    fn kh4_set_speed(left: c_int, right: c_int, dev: *mut KnetDev) -> c_int;
    fn kh4_get_position(left: *mut c_int, right: *mut c_int, dev: *mut KnetDev) -> c_int;
    fn kh4_get_speed(left: *mut c_int, right: *mut c_int, dev: *mut KnetDev) -> c_int;
}

fn check(call: &'static str, rc: c_int) -> Result<(), BackendError> {
    if rc < 0 {
        Err(BackendError::Hardware { call, code: rc })
    } else {
        Ok(())
    }
}

fn clamp_i16(v: c_int) -> i16 {
    i16::try_from(v).unwrap_or(if v < 0 { i16::MIN } else { i16::MAX })
}

/// Motors, encoders and WiFi RSSI of a Khepera IV.
pub struct KheperaBackend {
    dev: NonNull<KnetDev>,
    speed_mode: bool,
    odometry: EncoderOdometry,
    rssi: IwRssiReader,
}

impl std::fmt::Debug for KheperaBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KheperaBackend")
            .field("speed_mode", &self.speed_mode)
            .finish_non_exhaustive()
    }
}

impl KheperaBackend {
    /// `kb_init`, `knet_open("Khepera4:dsPic", KNET_BUS_I2C, 0, NULL)`, motors stopped in speed
    /// mode; RSSI from `iw dev <iface> station dump` every `rssi_refresh`.
    pub fn open(iface: &str, peers: PeerMap, rssi_refresh: Duration) -> Result<Self, BackendError> {
        // SAFETY: kb_init accepts argc = 0 with a null argv.
        check("kb_init", unsafe { kb_init(0, std::ptr::null_mut()) })?;
        let name = CString::new("Khepera4:dsPic").map_err(|e| BackendError::Init(e.to_string()))?;
        // SAFETY: name is a valid C string for the duration of the call; argv may be null.
        let raw = unsafe { knet_open(name.as_ptr(), KNET_BUS_I2C, 0, std::ptr::null_mut()) };
        let dev = NonNull::new(raw)
            .ok_or_else(|| BackendError::Init("knet_open(Khepera4:dsPic) returned NULL".into()))?;
        let rssi = IwRssiReader::spawn(iface, peers, rssi_refresh)?;
        let mut backend = Self {
            dev,
            speed_mode: false,
            odometry: EncoderOdometry::new(KheperaIv.axle_m()),
            rssi,
        };
        backend.set_wheel_speeds(0, 0)?;
        backend.read_odometry()?;
        Ok(backend)
    }
}

impl RobotBackend for KheperaBackend {
    fn set_wheel_speeds(&mut self, left: i16, right: i16) -> Result<(), BackendError> {
        if !self.speed_mode {
            // SAFETY: dev is the non-null handle returned by knet_open.
            check("kh4_SetMode", unsafe {
                kh4_SetMode(KH4_REG_SPEED, self.dev.as_ptr())
            })?;
            self.speed_mode = true;
        }
        // SAFETY: as above.
        check("kh4_set_speed", unsafe {
            kh4_set_speed(c_int::from(left), c_int::from(right), self.dev.as_ptr())
        })
    }

    fn stop(&mut self) -> Result<(), BackendError> {
        // Zero speed first (regulated stop), then idle the controller.
        // SAFETY: dev is the non-null handle returned by knet_open.
        let speed = check("kh4_set_speed", unsafe {
            kh4_set_speed(0, 0, self.dev.as_ptr())
        });
        // SAFETY: as above.
        let idle = check("kh4_SetMode", unsafe {
            kh4_SetMode(KH4_REG_IDLE, self.dev.as_ptr())
        });
        self.speed_mode = false;
        speed.and(idle)
    }

    fn read_odometry(&mut self) -> Result<Odometry, BackendError> {
        let (mut pl, mut pr, mut sl, mut sr): (c_int, c_int, c_int, c_int) = (0, 0, 0, 0);
        // SAFETY: the out-pointers point to live locals; dev is valid.
        check("kh4_get_position", unsafe {
            kh4_get_position(&mut pl, &mut pr, self.dev.as_ptr())
        })?;
        // SAFETY: as above.
        check("kh4_get_speed", unsafe {
            kh4_get_speed(&mut sl, &mut sr, self.dev.as_ptr())
        })?;
        let pose = self.odometry.update(pl, pr);
        Ok(Odometry {
            x_m: pose.x,
            y_m: pose.y,
            theta_rad: pose.theta,
            left_speed: clamp_i16(sl),
            right_speed: clamp_i16(sr),
        })
    }

    fn read_peer_rssi(&mut self, out: &mut Vec<PeerRssi>) -> Result<(), BackendError> {
        self.rssi.read(out);
        Ok(())
    }
}
