//! The paper's use of GPS: switching in time, not fusing (section 4.2).
//!
//! The global pose lives in the datum's local frame. While the fix is good its position comes from GPS: every good
//! fix re-anchors it, and between fixes it moves with the dead-reckoned track. When the fix degrades, is lost, or
//! jumps outside the gate, the global pose carries on from the last anchor by dead reckoning, so losing GPS never
//! moves it. Hysteresis: one bad fix (or silence for `fix_timeout_s`) loses GPS; regaining it takes
//! `regain_fixes` consecutive good fixes over `regain_min_s`, and fixes between the good and lost sigma thresholds
//! keep the current state. On regaining, the pose moves to GPS by what dead reckoning drifted during the outage:
//! that correction is the only discontinuity of the global pose, and the local (dead-reckoning) pose has none.
//!
//! The covariance of the global pose is reset to the fix's sigma at each anchor and grows with the dead-reckoned
//! steps in between and through an outage. The rotation between the dead-reckoning frame and the datum frame,
//! delta, is observed from the GPS track on every stretch of good fixes (`heading_alignment`) and refined by a
//! Kalman update of the global heading, whose variance is delta's: configured or not, the global heading is
//! corrected while GPS is good, and its variance falls to what the track says. Without a configured bearing the
//! first alignment takes a straight stretch and sets delta outright.

use super::config::{GpsSwitchConfig, PoseNoiseConfig};
use super::dead_reckoning::{CovariantPose, Step};
use super::heading_alignment::{HeadingAlignment, HeadingUpdate, Rotation, TrackPoint};
use super::odometry::Pose2;
use crate::geodesy::{Datum, Geodetic, LocalFrame};
use crate::measurement::{GpsFix, GpsQuality};
use crate::pose::GlobalPose;
use nalgebra::{Rotation2, Vector2, Vector3};
use serde::Serialize;

/// Whether the global position comes from GPS.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GpsState {
    /// There has not been a good fix yet.
    NoFix,
    /// The fix is good: the global position is anchored on it.
    Good,
    /// Degraded or lost: dead reckoning from the last good fix.
    Lost,
}

/// What the estimator reports about GPS.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GpsStatus {
    pub state: GpsState,
    /// The datum of the global frame, once there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub datum: Option<Datum>,
    /// The rotation between the dead-reckoning frame and the datum frame is known (configured or aligned).
    pub heading_aligned: bool,
    /// 1-sigma of the global heading, degrees: of that rotation, refined from the GPS track.
    pub heading_sigma_deg: f64,
    /// Stretches of the GPS track that refined the rotation.
    pub heading_updates: u64,
    /// Stretches whose rotation lay outside `heading_gate_sigmas` of the estimate, not used.
    pub heading_rejected: u64,
    /// Fixes that anchored the global pose.
    pub fixes_used: u64,
    /// Fixes of poor quality (status, sigma, satellites), not used.
    pub fixes_poor: u64,
    /// Fixes of good quality rejected by the gate (multipath jumps).
    pub fixes_gated: u64,
    /// Fixes with non-finite or impossible values.
    pub fixes_invalid: u64,
    /// Switches between GPS and dead reckoning.
    pub switches: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum FixClass {
    Good,
    Neutral,
    Poor,
}

/// The switch and the global pose it maintains.
#[derive(Clone, Debug)]
pub struct GpsSwitch {
    cfg: GpsSwitchConfig,
    noise: PoseNoiseConfig,
    frame: Option<LocalFrame>,
    height_known: bool,
    aligned: bool,
    /// Rotation from the dead-reckoning frame to the datum frame, rad.
    delta: f64,
    global: CovariantPose,
    state: GpsState,
    good_streak: u32,
    streak_start: f64,
    gated_streak: u32,
    /// Where the first fix of the current streak lay relative to the prediction: the streak goes on only while the
    /// gated fixes agree with each other.
    streak_miss: Vector2<f64>,
    last_fix_t: Option<f64>,
    last_good: Option<(f64, f64)>,
    alignment: HeadingAlignment,
    /// Counts the changes to the global pose other than dead-reckoning steps (placing, anchoring, heading updates).
    revision: u64,
    status: GpsStatus,
}

/// Where dead reckoning stands when a fix arrives.
#[derive(Clone, Copy, Debug)]
pub struct DeadReckoningAt {
    /// The dead-reckoned pose now (after the latest integration step).
    pub now: Pose2,
    /// The dead-reckoned pose extrapolated to the fix's time.
    pub at_fix: Pose2,
    /// Metres travelled since start.
    pub distance: f64,
}

impl GpsSwitch {
    pub fn new(cfg: &GpsSwitchConfig, noise: &PoseNoiseConfig, datum: Option<&locd_types::Datum>) -> Self {
        let mut s = GpsSwitch {
            cfg: cfg.clone(),
            noise: noise.clone(),
            frame: None,
            height_known: false,
            aligned: false,
            delta: 0.0,
            global: CovariantPose::default(),
            state: GpsState::NoFix,
            good_streak: 0,
            streak_start: 0.0,
            gated_streak: 0,
            streak_miss: Vector2::zeros(),
            last_fix_t: None,
            last_good: None,
            alignment: HeadingAlignment::default(),
            revision: 0,
            status: GpsStatus {
                state: GpsState::NoFix,
                datum: None,
                heading_aligned: false,
                heading_sigma_deg: 0.0,
                heading_updates: 0,
                heading_rejected: 0,
                fixes_used: 0,
                fixes_poor: 0,
                fixes_gated: 0,
                fixes_invalid: 0,
                switches: 0,
            },
        };
        if let Some(d) = datum {
            // The robot starts at the configured origin (the paper's point o), facing the configured bearing.
            s.set_frame(
                Geodetic {
                    lat: d.lat,
                    lon: d.lon,
                    height: d.height,
                },
                d.y_axis_bearing_deg,
            );
            s.height_known = true;
        }
        s
    }

    fn set_frame(&mut self, origin: Geodetic, bearing: Option<f64>) {
        let datum = Datum {
            origin,
            y_axis_bearing_deg: bearing.unwrap_or(0.0),
        };
        self.frame = Some(LocalFrame::new(datum));
        self.aligned = bearing.is_some();
        self.global.cov[(2, 2)] = if self.aligned {
            self.cfg.bearing_sigma_deg.to_radians().powi(2)
        } else {
            self.noise.unaligned_heading_var
        };
    }

    pub fn state(&self) -> GpsState {
        self.state
    }

    pub fn status(&self) -> GpsStatus {
        GpsStatus {
            state: self.state,
            datum: self.frame.map(|f| *f.datum()),
            heading_aligned: self.aligned,
            heading_sigma_deg: self.global.cov[(2, 2)].max(0.0).sqrt().to_degrees(),
            ..self.status
        }
    }

    /// Time and distance of the last fix that anchored the pose.
    pub fn last_good(&self) -> Option<(f64, f64)> {
        self.last_good
    }

    /// The global pose as dead reckoning carries it, and how often GPS has changed it.
    pub fn dead_reckoned(&self) -> (&CovariantPose, u64) {
        (&self.global, self.revision)
    }

    /// Replaces the global pose with the same steps integrated again (`rest_correction`); only while GPS has not
    /// changed it since they began. The correction turns the global heading against the dead-reckoning frame's,
    /// so the rotation between the two frames turns with it: the reported heading is the local one plus delta,
    /// and the next fix carries the dead reckoning since it into the datum frame by delta.
    pub fn replace_dead_reckoned(&mut self, global: CovariantPose) {
        self.delta += global.pose.theta - self.global.pose.theta;
        self.global = global;
    }

    /// Carries the global pose through one dead-reckoning step.
    pub fn on_step(&mut self, step: &Step) {
        self.global.advance(step, &self.noise);
        self.alignment.on_step(step, &self.noise);
    }

    /// Time passes: a receiver that stopped talking loses GPS.
    pub fn on_time(&mut self, t: f64) {
        if self.state == GpsState::Good {
            if let Some(last) = self.last_fix_t {
                if t - last > self.cfg.fix_timeout_s {
                    tracing::warn!(silent_s = t - last, "no GPS fix; dead reckoning from the last good fix");
                    self.switch_to(GpsState::Lost);
                }
            }
        }
    }

    /// The global pose, in the datum frame and in WGS-84, once a datum exists.
    pub fn global(&self, local: &CovariantPose) -> Option<GlobalPose> {
        self.in_datum_frame(&self.global, local.pose.theta + self.delta)
    }

    /// Another estimate of the global pose (`fusion::fused_global`'s), with its own heading, in both
    /// representations, once a datum exists.
    pub fn global_of(&self, pose: &CovariantPose) -> Option<GlobalPose> {
        self.in_datum_frame(pose, pose.pose.theta)
    }

    fn in_datum_frame(&self, pose: &CovariantPose, theta: f64) -> Option<GlobalPose> {
        let frame = self.frame.as_ref()?;
        let g = frame.to_geodetic_at_datum_height(pose.pose.x, pose.pose.y);
        Some(GlobalPose {
            pose: crate::pose::PlanarPose {
                x: pose.pose.x,
                y: pose.pose.y,
                theta,
                cov: pose.cov_array(),
            },
            lat: g.lat,
            lon: g.lon,
            height: self.height_known.then_some(g.height),
        })
    }

    /// The position of a fix in the datum frame, metres, if it is one to use: valid, once the frame exists, and not
    /// of poor quality (status, sigma, satellites).
    pub fn usable_fix_position(&self, fix: &GpsFix) -> Option<Vector2<f64>> {
        let frame = self.frame.as_ref()?;
        if !valid(fix) || self.classify(fix) == FixClass::Poor {
            return None;
        }
        let height = fix.height.unwrap_or(frame.datum().origin.height);
        let p = frame.to_local(&Geodetic {
            lat: fix.lat,
            lon: fix.lon,
            height,
        });
        Some(Vector2::new(p.x, p.y))
    }

    fn classify(&self, fix: &GpsFix) -> FixClass {
        let sats_ok = fix.satellites.is_none_or(|n| n >= self.cfg.min_satellites);
        if fix.quality != GpsQuality::Good || fix.sigma > self.cfg.lost_sigma_m || !sats_ok {
            FixClass::Poor
        } else if fix.sigma <= self.cfg.good_sigma_m {
            FixClass::Good
        } else {
            FixClass::Neutral
        }
    }

    /// One fix from the receiver.
    pub fn on_fix(&mut self, fix: &GpsFix, dr: &DeadReckoningAt) {
        if !valid(fix) {
            self.status.fixes_invalid += 1;
            tracing::warn!(?fix, "GPS fix with impossible values rejected");
            return;
        }
        self.last_fix_t = Some(fix.t);
        let mut class = self.classify(fix);
        if class == FixClass::Poor {
            self.status.fixes_poor += 1;
        }
        // Every fix after the one that placed the frame is gated, before GPS is first good too: otherwise a
        // corrupted fix that decodes (NMEA's XOR checksum lets some through) can complete the first regain streak
        // and anchor the pose hundreds of kilometres away.
        let placed_frame = self.frame.is_none();
        if placed_frame {
            if class != FixClass::Good {
                return;
            }
            let origin = Geodetic {
                lat: fix.lat,
                lon: fix.lon,
                height: fix.height.unwrap_or(0.0),
            };
            tracing::info!(lat = fix.lat, lon = fix.lon, "datum taken from the first good fix");
            self.set_frame(origin, None);
            self.height_known = fix.height.is_some();
            self.revision += 1;
            // The robot is at the origin at the fix's time.
            let off = Rotation2::new(self.delta) * (xy(&dr.now) - xy(&dr.at_fix));
            self.global.pose = Pose2 {
                x: off.x,
                y: off.y,
                theta: dr.now.theta + self.delta,
            };
        }
        let frame = self.frame.expect("frame set above");
        let height = fix.height.unwrap_or(frame.datum().origin.height);
        let p3: Vector3<f64> = frame.to_local(&Geodetic {
            lat: fix.lat,
            lon: fix.lon,
            height,
        });
        let p = Vector2::new(p3.x, p3.y);

        // Where dead reckoning puts the robot at the fix's time, in the global frame.
        let predicted = xy(&self.global.pose) - Rotation2::new(self.delta) * (xy(&dr.now) - xy(&dr.at_fix));
        let mut reset = false;
        if !placed_frame && class != FixClass::Poor {
            let var = fix.sigma * fix.sigma + 0.5 * (self.global.cov[(0, 0)] + self.global.cov[(1, 1)]);
            let gate = self.cfg.gate_sigmas * var.sqrt() + self.cfg.gate_margin_m;
            let miss_vector = p - predicted;
            let miss = miss_vector.norm();
            if miss > gate {
                // A track that is wrong puts every fix off by the same offset; multipath throws them about. Only
                // fixes that agree with the streak's first count towards re-anchoring.
                if self.gated_streak == 0 || (miss_vector - self.streak_miss).norm() > gate {
                    self.gated_streak = 0;
                    self.streak_miss = miss_vector;
                }
                self.gated_streak += 1;
                if self.gated_streak <= self.cfg.reset_after_rejections {
                    self.status.fixes_gated += 1;
                    tracing::debug!(miss, gate, "GPS fix outside the gate; treated as lost");
                    class = FixClass::Poor;
                } else {
                    tracing::warn!(
                        miss,
                        gate,
                        streak = self.gated_streak,
                        "GPS disagrees for too long; re-anchoring on it"
                    );
                    self.gated_streak = 0;
                    reset = true;
                }
            } else {
                self.gated_streak = 0;
            }
        }

        match (self.state, class) {
            // The dead-reckoned track, not the receiver, was wrong: take the fix as it is.
            (_, FixClass::Good | FixClass::Neutral) if reset => {
                self.switch_to(GpsState::Good);
                self.anchor(fix, p, dr);
            }
            (GpsState::Good, FixClass::Poor) => {
                tracing::info!(t = fix.t, sigma = fix.sigma, quality = ?fix.quality, "GPS degraded; dead reckoning");
                self.switch_to(GpsState::Lost);
            }
            (GpsState::Good, _) => self.anchor(fix, p, dr),
            (_, FixClass::Good) => {
                if self.good_streak == 0 {
                    self.streak_start = fix.t;
                }
                self.good_streak += 1;
                if self.good_streak >= self.cfg.regain_fixes && fix.t - self.streak_start >= self.cfg.regain_min_s {
                    let jump = (p - predicted).norm();
                    tracing::info!(t = fix.t, correction_m = jump, "GPS good; global position from GPS");
                    self.switch_to(GpsState::Good);
                    self.anchor(fix, p, dr);
                }
            }
            (_, _) => self.good_streak = 0,
        }
    }

    fn switch_to(&mut self, state: GpsState) {
        if state != self.state {
            if self.state != GpsState::NoFix {
                self.status.switches += 1;
            }
            self.state = state;
        }
        self.good_streak = 0;
        if state != GpsState::Good {
            self.alignment.restart();
        }
    }

    fn anchor(&mut self, fix: &GpsFix, p: Vector2<f64>, dr: &DeadReckoningAt) {
        let here = TrackPoint {
            gps: p,
            local: xy(&dr.at_fix),
            theta: dr.at_fix.theta,
            sigma: fix.sigma,
        };
        let max_turn = (!self.aligned).then(|| self.cfg.align_max_turn_deg.to_radians());
        let current = Rotation {
            delta: self.delta,
            var: if self.aligned {
                self.global.cov[(2, 2)]
            } else {
                f64::INFINITY
            },
        };
        let update = self.alignment.on_fix(
            here,
            current,
            self.cfg.align_min_distance_m,
            max_turn,
            self.cfg.heading_gate_sigmas,
        );
        self.observe_heading(update);
        let since_fix = Rotation2::new(self.delta) * (xy(&dr.now) - xy(&dr.at_fix));
        self.global.pose = Pose2 {
            x: p.x + since_fix.x,
            y: p.y + since_fix.y,
            theta: dr.now.theta + self.delta,
        };
        let var = fix.sigma * fix.sigma;
        let theta_var = self.global.cov[(2, 2)];
        self.global.cov = nalgebra::Matrix3::from_diagonal(&Vector3::new(var, var, theta_var));
        // The position is the fix's now, whose error has nothing to do with the wheels' slip.
        self.global.slip_cov = Vector3::zeros();
        self.last_good = Some((fix.t, dr.distance));
        self.status.fixes_used += 1;
        self.revision += 1;
    }

    /// What the GPS track said about the rotation at this fix: the first estimate aligns the frame, later ones
    /// replace the rotation and the global heading's variance, which is the rotation's.
    fn observe_heading(&mut self, update: HeadingUpdate) {
        match update {
            HeadingUpdate::None => {}
            HeadingUpdate::Rejected { innovation, sigma } => {
                self.status.heading_rejected += 1;
                tracing::debug!(
                    innovation_deg = innovation.to_degrees(),
                    sigma_deg = sigma.to_degrees(),
                    "heading from the GPS track outside the gate; not used"
                );
            }
            HeadingUpdate::Estimate {
                rotation,
                observed,
                baseline_m,
            } => {
                if !self.aligned {
                    self.aligned = true;
                    tracing::info!(
                        delta_deg = observed.delta.to_degrees(),
                        over_m = baseline_m,
                        "heading aligned from the GPS track"
                    );
                }
                self.delta = rotation.delta;
                self.global.cov[(2, 2)] = rotation.var;
                self.global.restart_bias_time();
                self.status.heading_updates += 1;
            }
        }
    }
}

/// Whether a fix's values are possible at all.
fn valid(fix: &GpsFix) -> bool {
    fix.lat.is_finite()
        && fix.lon.is_finite()
        && fix.lat.abs() <= 90.0
        && fix.lon.abs() <= 180.0
        && fix.sigma.is_finite()
        && fix.sigma >= 0.0
        && fix.height.is_none_or(f64::is_finite)
}

fn xy(p: &Pose2) -> Vector2<f64> {
    Vector2::new(p.x, p.y)
}
