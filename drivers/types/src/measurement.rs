//! What the device tasks hand to the estimator: timestamped, decoded, still uncalibrated measurements.
//!
//! `t` is always seconds on the daemon's monotonic clock (`locd::clock`), the moment the bytes that carried
//! the measurement arrived (corrected by the device's own clock where it has one, as the gyro board does). The
//! estimator orders and aligns by these times and reads no clock itself, so a recording replays bit for bit.

use serde::{Deserialize, Serialize};

/// Seconds on the monotonic clock of the daemon (or of the recording being replayed).
pub type Seconds = f64;

/// One measurement from one device.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Measurement {
    Wheels(WheelSpeeds),
    Gyro(GyroRate),
    Gps(GpsFix),
}

impl Measurement {
    pub fn t(&self) -> Seconds {
        match self {
            Measurement::Wheels(m) => m.t,
            Measurement::Gyro(m) => m.t,
            Measurement::Gps(m) => m.t,
        }
    }
}

/// Encoder wheel speeds from one SIP, as the robot reports them (before alpha).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WheelSpeeds {
    pub t: Seconds,
    /// Left wheel pair, mm/s, forward positive.
    pub left: f64,
    /// Right wheel pair, mm/s, forward positive.
    pub right: f64,
    /// The robot's own dead-reckoned pose from the same SIP, where the driver decoded it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub odometry: Option<WheelOdometry>,
}

/// The robot's odometric pose as it reports it (raw encoder integration, before any calibration), unwrapped from
/// the SIP's 15-bit counters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WheelOdometry {
    /// Metres since the first SIP of the session, along the robot's odometric x axis (its heading at power-up or
    /// the last odometry reset).
    pub x: f64,
    /// Metres since the first SIP of the session, along the robot's odometric y axis (90° counter-clockwise of x).
    pub y: f64,
    /// The robot's heading in its odometric frame, radians in (-π, π], counter-clockwise positive.
    pub theta: f64,
}

/// Where a yaw-rate sample came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum GyroSource {
    /// The QRS14 read through the serial ADC board.
    #[default]
    Adc,
    /// The Pioneer's factory gyro, in GYROpac packets over P2OS.
    Gyropac,
}

impl GyroSource {
    pub fn is_adc(&self) -> bool {
        *self == GyroSource::Adc
    }
}

/// One yaw-rate sample, raw: the bias is not removed (the estimator owns the bias).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GyroRate {
    pub t: Seconds,
    /// deg/s, counter-clockwise (yaw increasing) positive.
    pub rate: f64,
    /// The sample was at or beyond the sensor's range and must not be trusted.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub saturated: bool,
    /// Left out of a line when it is the ADC board, as every emulator file and hand-written example has it.
    #[serde(default, skip_serializing_if = "GyroSource::is_adc")]
    pub source: GyroSource,
}

/// The driver's verdict on a fix, from solution status, satellites and reported errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum GpsQuality {
    #[default]
    Good,
    Degraded,
    None,
}

/// One position fix from the GPS receiver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GpsFix {
    pub t: Seconds,
    /// WGS-84 latitude, degrees.
    pub lat: f64,
    /// WGS-84 longitude, degrees.
    pub lon: f64,
    /// 1-sigma horizontal position error, metres.
    pub sigma: f64,
    #[serde(default)]
    pub quality: GpsQuality,
    /// Height above the WGS-84 ellipsoid, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<f64>,
    /// Satellites used in the solution.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub satellites: Option<u8>,
    /// Horizontal speed over ground, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
    /// Track over ground, degrees clockwise from true north.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<f64>,
    /// GPS time of the fix, seconds of the GPS week, where the receiver gave it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gps_time: Option<f64>,
    /// What the receiver itself said about the fix, where it said it (the inputs of `quality`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub receiver: Option<Box<GpsReport>>,
}

impl GpsFix {
    /// A fix of a position, its sigma and the driver's verdict alone: what a line of the emulator's measurement
    /// files holds.
    pub fn position(t: Seconds, lat: f64, lon: f64, sigma: f64, quality: GpsQuality) -> GpsFix {
        GpsFix {
            t,
            lat,
            lon,
            sigma,
            quality,
            height: None,
            satellites: None,
            speed: None,
            track: None,
            gps_time: None,
            receiver: None,
        }
    }
}

/// The receiver's own account of a fix: solution status, position type and reported errors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct GpsReport {
    /// NovAtel solution status word (`SOL_COMPUTED`, `INSUFFICIENT_OBS`, ...), OEM logs only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solution_status: Option<String>,
    /// NovAtel position type (`SINGLE`, `WAAS`, `NARROW_INT`, ...) or `gga-<quality digit>` for NMEA.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_type: Option<String>,
    /// Reported 1-sigma errors, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lat_sigma: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lon_sigma: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_sigma: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hdop: Option<f64>,
    /// Satellites tracked (in view), as opposed to used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub satellites_tracked: Option<u8>,
    /// Which logs carried the fix: `oem4`, `oem3` or `nmea`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}
