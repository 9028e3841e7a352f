//! The Pioneer AT on a pseudo-terminal: P2OS's robot side (from the `p2os` crate's [`RobotSession`]) over a
//! [`PtyDevice`], with the world's encoders behind the SIPs and the world's motor controller behind the commands.
//!
//! What a client sees, following what ARIA and ROS p2os expect (see the P2OS spec's client notes):
//! - junk before SYNC0 is skipped (ARIA's `WMS2\r`); SYNC0-2 are echoed / answered with name, class `Pioneer` and
//!   subclass `pionat` or `p2at`; OPEN with or without its argument starts the session with motors disabled;
//! - a SIP every 100 ms (type 0x33 while moving) with XPOS/YPOS on 15 wrapping bits, THPOS within half a turn, and
//!   the encoders' mean wheel speeds over the cycle in the model's velocity units;
//! - a CONFIG reply on request with reset-baud 0 (so ARIA does not try HOSTBAUD) and gyro type 1 (analog gyro read
//!   through GYROpac); HOSTBAUD is accepted and ignored, as a pty has no baud rate;
//! - GYROpac before each SIP after GYRO 1: one 10-bit reading per 25 ms, made from the world's true yaw rate with
//!   ARIA's conversion inverted plus a bias; ENCODER packets after ENCODER 1 (once) or 2 (every cycle);
//! - after SONAR 1, one disc of the model's ring fired every sonar cycle (40 ms) against the world's obstacles
//!   ([`SonarRing`]), each SIP carrying the readings new since the last one and FLAGS saying which arrays are on;
//!   SONAR 0 (and CLOSE) stops them;
//! - the SIP's tail as AROS sends it (battery in decivolts, charge state, rotational velocity, fault flags, lateral
//!   velocity, no temperature sensor, state of charge), and a CONFIG packet with every field through the gyro
//!   firmware version;
//! - MOVE (position mode) on models whose firmware has it; the SIP cycle keeps its absolute deadlines, a tick missed
//!   while the process was starved being sent at once;
//! - the motors stop when no client packet came for the watchdog period (2 s) and resume on the next packet;
//! - CLOSE ends the session; a new handshake starts a new one. Unplugging the pty keeps the robot's session (a real
//!   robot does not notice a pulled cable), so a client reconnecting finds SIPs streaming and must CLOSE first.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use p2os::{
    Command, ConfigPacket, EncoderMode, EncoderPacket, GyroPacket, GyroReading, Identity, RobotEvent, RobotSession,
    SipTail, SonarReading, StandardSip,
};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use tokio::time::{Instant, MissedTickBehavior};

use crate::emu::line::{LineHandle, SerialLine};
use crate::motor_control::{DriveCommand, MotionLimits};
use crate::obstacles::Footprint;
use crate::pty::PtyDevice;
use crate::sensors::encoders::{wheel_speeds, EncoderSnapshot, PlatformUnits, WheelReport};
use crate::sensors::sonar::{SonarRing, SonarSettings};
use crate::world::SharedWorld;

/// Which Pioneer the emulator claims to be.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RobotModel {
    /// Pioneer 1 AT with PSOS: the paper's robot.
    #[default]
    Pionat,
    /// Pioneer 2 AT.
    P2at,
}

impl RobotModel {
    /// The SYNC2 subclass.
    pub fn subclass(&self) -> &'static str {
        match self {
            RobotModel::Pionat => "pionat",
            RobotModel::P2at => "p2at",
        }
    }

    /// The model's conversion factors and limits, from the P2OS crate's table (what a client will use).
    pub fn params(&self) -> p2os::model::ModelParams {
        p2os::model::ModelParams::lookup_or_generic(self.subclass())
    }

    /// The body the world checks for collisions: the Pioneer 1 AT's 50 by 49 cm over its wheels, the Pioneer 2
    /// AT's from ARIA's parameters.
    pub fn footprint(&self) -> Footprint {
        match self {
            RobotModel::Pionat => Footprint::default(),
            RobotModel::P2at => {
                let p = self.params();
                Footprint {
                    length_m: p.length_mm / 1000.0,
                    width_m: p.width_mm / 1000.0,
                }
            }
        }
    }

    /// Conversion factors of the SIP fields.
    pub fn units(&self) -> PlatformUnits {
        PlatformUnits::from_model(&self.params())
    }

    /// VEL2's mm/s per unit.
    pub fn vel2_divisor(&self) -> f64 {
        self.params().vel2_divisor
    }
}

impl std::str::FromStr for RobotModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "pionat" => Ok(RobotModel::Pionat),
            "p2at" => Ok(RobotModel::P2at),
            other => Err(format!("unknown robot model {other:?} (pionat or p2at)")),
        }
    }
}

/// ARIA's GYROpac conversion: deg/s per ADC count (5 V over 1023 counts, 300 deg/s per 2.5 V, GyroScaler 1.626).
pub const GYROPAC_DEG_S_PER_COUNT: f64 = 5.0 / 1023.0 * (300.0 / 2.5) * 1.626;
/// The GYROpac reading at rest with no bias.
pub const GYROPAC_CENTRE: f64 = 512.0;

/// How the factory gyro behind GYROpac behaves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GyropacSettings {
    /// Bias, deg/s: the rate a still gyro reads.
    pub bias_deg_s: f64,
    /// White noise, deg/s (1 sigma per reading); it also dithers the coarse ADC step.
    pub noise_deg_s: f64,
    /// The temperature byte.
    pub temperature: u8,
}

impl Default for GyropacSettings {
    fn default() -> Self {
        GyropacSettings {
            bias_deg_s: 0.4,
            noise_deg_s: 0.3,
            temperature: 128,
        }
    }
}

/// The emulated robot's identity and timing.
#[derive(Clone, Debug)]
pub struct RobotEmulatorSettings {
    pub model: RobotModel,
    /// SYNC2 robot name.
    pub name: String,
    pub watchdog: Duration,
    pub sip_cycle: Duration,
    pub gyropac: GyropacSettings,
    /// Seed of the GYROpac noise.
    pub seed: u64,
    /// The sonar ring's behaviour (its discs are the model's).
    pub sonar: SonarSettings,
    /// What BATTERY reports, decivolts.
    pub battery_decivolts: u8,
}

impl Default for RobotEmulatorSettings {
    fn default() -> Self {
        RobotEmulatorSettings {
            model: RobotModel::Pionat,
            name: "locd-emu".into(),
            watchdog: p2os::robot::DEFAULT_WATCHDOG,
            sip_cycle: Duration::from_millis(100),
            gyropac: GyropacSettings::default(),
            seed: 1,
            sonar: SonarSettings::default(),
            battery_decivolts: 130,
        }
    }
}

/// Counters of what the emulator did, for tests and `locd-emu`'s log.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RobotEmulatorStats {
    /// Sessions opened (OPEN received).
    pub sessions: u64,
    /// Sessions ended by CLOSE.
    pub closes: u64,
    pub sips_sent: u64,
    pub gyro_packets_sent: u64,
    pub encoder_packets_sent: u64,
    pub config_packets_sent: u64,
    /// Sonar discs fired.
    pub sonar_firings: u64,
    /// Times the watchdog stopped the motors.
    pub watchdog_stops: u64,
    /// Client frames with bad checksums or junk bytes skipped.
    pub rejected_frames: u64,
    pub skipped_bytes: u64,
    /// Bytes dropped because nobody read the line (the pty buffer was full) or it was unplugged.
    pub dropped_bytes: u64,
    /// Commands received and applied, by the emulator's count.
    pub commands: u64,
    /// Whether a session is open now.
    pub open: bool,
    /// Whether the watchdog holds the motors now.
    pub watchdog_stopped: bool,
}

/// Controls a running robot emulator.
#[derive(Clone)]
pub struct RobotEmulatorHandle {
    line: LineHandle,
    stats: Arc<Mutex<RobotEmulatorStats>>,
}

impl RobotEmulatorHandle {
    /// A copy of the counters.
    pub fn stats(&self) -> RobotEmulatorStats {
        self.stats.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The serial line: unplug, replug, line faults. Unplugging keeps the robot's session, as a real robot does
    /// not notice a pulled cable.
    pub fn line(&self) -> &LineHandle {
        &self.line
    }
}

/// The Pioneer AT emulator.
pub struct RobotEmulator {
    settings: RobotEmulatorSettings,
    world: SharedWorld,
    line: SerialLine,
    handle: LineHandle,
    session: RobotSession,
    stats: Arc<Mutex<RobotEmulatorStats>>,
    rng: StdRng,
    gyro_readings: Vec<GyroReading>,
    sonar: SonarRing,
    /// Sonar readings since the last SIP, at most one per disc (the latest).
    sonar_readings: Vec<SonarReading>,
    last_snapshot: EncoderSnapshot,
    /// The wheel speeds of the last SIP, repeated by a SIP made up for a missed tick before the world moved on.
    last_speeds: WheelReport,
    epoch: Instant,
}

impl RobotEmulator {
    /// An emulator on `device`, driving and reading `world`.
    pub fn new(settings: RobotEmulatorSettings, world: SharedWorld, device: PtyDevice) -> RobotEmulator {
        let identity = Identity::new(settings.name.clone(), "Pioneer", settings.model.subclass());
        let session = RobotSession::new(identity).with_watchdog(settings.watchdog);
        let last_snapshot = world.lock().encoder_snapshot();
        let (line, handle) = SerialLine::new(device, settings.seed ^ 0x11e);
        let sonar = SonarRing::new(
            settings.sonar.clone(),
            settings.model.params().sonar,
            settings.seed ^ 0x50a4,
        );
        RobotEmulator {
            line,
            handle,
            rng: StdRng::seed_from_u64(settings.seed),
            settings,
            world,
            session,
            stats: Arc::default(),
            gyro_readings: Vec::new(),
            sonar,
            sonar_readings: Vec::new(),
            last_snapshot,
            last_speeds: WheelReport { left: 0.0, right: 0.0 },
            epoch: Instant::now(),
        }
    }

    /// Starts the emulator on the current tokio runtime. It runs until the task is aborted.
    pub fn spawn(self) -> (RobotEmulatorHandle, tokio::task::JoinHandle<()>) {
        let handle = RobotEmulatorHandle {
            line: self.handle.clone(),
            stats: self.stats.clone(),
        };
        let task = tokio::spawn(self.run());
        (handle, task)
    }

    fn now(&self) -> p2os::Time {
        self.epoch.elapsed()
    }

    async fn run(mut self) {
        // The controller's cycle is fixed: a tick missed while the process was starved is made up at once, so the
        // SIPs keep their count per second (a client times out on whole missing cycles, not on late ones).
        let mut sip_tick = tokio::time::interval(self.settings.sip_cycle);
        sip_tick.set_missed_tick_behavior(MissedTickBehavior::Burst);
        let mut gyro_tick = tokio::time::interval(Duration::from_secs_f64(p2os::gyropac::GYRO_SAMPLE_PERIOD));
        gyro_tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut sonar_tick = tokio::time::interval(Duration::from_millis(self.settings.sonar.cycle_ms.max(1)));
        sonar_tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut buf = [0u8; 512];
        loop {
            let watchdog_at = self
                .session
                .watchdog_deadline()
                .filter(|_| !self.world.lock().controller().watchdog_stopped())
                .map(|d| self.epoch + d);
            tokio::select! {
                read = self.line.read(&mut buf), if self.line.is_open() => match read {
                    Ok(n) => {
                        let now = self.now();
                        self.session.handle_input(&buf[..n], now);
                        self.handle_events();
                    }
                    Err(e) => {
                        // With the emulator's own slave fd open, the master does not fail; if it does, back off
                        // instead of spinning.
                        tracing::warn!("robot pty read: {e}");
                        tokio::time::sleep(Duration::from_millis(100)).await;
                    }
                },
                _ = sip_tick.tick() => self.sip_cycle(),
                _ = gyro_tick.tick() => self.sample_gyro(),
                _ = sonar_tick.tick() => self.fire_sonar(),
                _ = sleep_until_opt(watchdog_at) => {}
                ctl = self.line.next_control() => self.line.apply(ctl),
            }
            self.update_watchdog();
            self.flush_output();
            self.publish_stats();
        }
    }

    fn update_watchdog(&mut self) {
        let expired = self.session.watchdog_expired(self.now());
        let mut world = self.world.lock();
        if expired != world.controller().watchdog_stopped() {
            world.set_watchdog_stopped(expired);
            if expired {
                self.stats.lock().unwrap_or_else(|p| p.into_inner()).watchdog_stops += 1;
                tracing::info!(
                    "robot watchdog: no client packet for {:?}, motors stopped",
                    self.settings.watchdog
                );
            }
        }
    }

    fn handle_events(&mut self) {
        while let Some(event) = self.session.poll_event() {
            match event {
                RobotEvent::Identified => tracing::debug!("robot: SYNC2 answered"),
                RobotEvent::Opened => {
                    let mut world = self.world.lock();
                    world.command(DriveCommand::Stop);
                    world.command(DriveCommand::Enable(false));
                    self.last_snapshot = world.encoder_snapshot();
                    drop(world);
                    self.gyro_readings.clear();
                    self.sonar_readings.clear();
                    self.stats.lock().unwrap_or_else(|p| p.into_inner()).sessions += 1;
                    tracing::info!("robot: session opened");
                }
                RobotEvent::Closed => {
                    let mut world = self.world.lock();
                    world.command(DriveCommand::Stop);
                    world.command(DriveCommand::Enable(false));
                    world.set_watchdog_stopped(false);
                    drop(world);
                    self.stats.lock().unwrap_or_else(|p| p.into_inner()).closes += 1;
                    tracing::info!("robot: session closed");
                }
                RobotEvent::Command(cmd) => self.apply(cmd),
                RobotEvent::BadCommand { number, error } => {
                    tracing::warn!("robot: undecodable command {number}: {error}");
                }
            }
        }
    }

    fn apply(&mut self, cmd: Command) {
        self.stats.lock().unwrap_or_else(|p| p.into_inner()).commands += 1;
        let drive = match cmd {
            Command::Vel(v) => Some(DriveCommand::Vel(f64::from(v))),
            Command::Move(mm) if self.settings.model.params().has_move => Some(DriveCommand::Move(f64::from(mm))),
            Command::RotVel(w) => Some(DriveCommand::RotVel(f64::from(w))),
            Command::Vel2 { left, right } => {
                let k = self.settings.model.vel2_divisor();
                Some(DriveCommand::Vel2 {
                    left: f64::from(left) * k,
                    right: f64::from(right) * k,
                })
            }
            Command::Head(h) => Some(DriveCommand::Head(f64::from(h))),
            Command::DeltaHead(h) => Some(DriveCommand::DHead(f64::from(h))),
            Command::Stop => Some(DriveCommand::Stop),
            Command::EStop => Some(DriveCommand::EStop),
            Command::Enable(on) => Some(DriveCommand::Enable(on)),
            Command::SetMaxVel(v) => Some(DriveCommand::SetMaxVel(f64::from(v))),
            Command::SetAccel(a) => Some(DriveCommand::SetAccel(f64::from(a))),
            Command::SetMaxRotVel(w) => Some(DriveCommand::SetMaxRotVel(f64::from(w))),
            Command::SetRotAccel(a) => Some(DriveCommand::SetRotAccel(f64::from(a))),
            Command::ResetOdometry => {
                let mut world = self.world.lock();
                world.reset_odometry();
                None
            }
            Command::RequestConfig => {
                let config = config_packet(&self.settings, &self.world.lock().settings().limits);
                if self.session.send_config(&config).is_ok() {
                    self.stats.lock().unwrap_or_else(|p| p.into_inner()).config_packets_sent += 1;
                }
                None
            }
            // ROTATE (9) is RVEL under another number (ARIA's documentation, AMRISim).
            Command::Other(ref raw) if raw.number() == 9 => match raw.arg() {
                p2os::Arg::Int(w) => Some(DriveCommand::RotVel(f64::from(*w))),
                _ => None,
            },
            // GYRO, ENCODER and SONAR are tracked by the session; HOSTBAUD is meaningless on a pty; the rest
            // (DIGOUT, BUMPSTALL, MOVE on a pionat, whose PSOS lacks it, ...) have no effect on the emulated world.
            other => {
                tracing::debug!("robot: {other:?} has no effect in the emulator");
                None
            }
        };
        if let Some(d) = drive {
            self.world.lock().command(d);
        }
    }

    fn sample_gyro(&mut self) {
        if !self.session.is_open() || !self.session.gyro_enabled() {
            return;
        }
        let g = self.settings.gyropac;
        let rate = self.world.truth().yaw_rate.to_degrees();
        let noise = Normal::new(0.0, g.noise_deg_s.max(0.0))
            .map(|n| n.sample(&mut self.rng))
            .unwrap_or(0.0);
        // ARIA: rate = -(reading - centre) * k, so reading = centre - rate / k (CCW reads below centre).
        let reading = (GYROPAC_CENTRE - (rate + g.bias_deg_s + noise) / GYROPAC_DEG_S_PER_COUNT)
            .round()
            .clamp(0.0, 1023.0) as u16;
        if self.gyro_readings.len() < p2os::gyropac::MAX_GYRO_READINGS {
            self.gyro_readings.push(GyroReading {
                rate: reading,
                temperature: g.temperature,
            });
        }
    }

    /// FLAGS bits 1-4: the sonar arrays firing (a p2at's front and rear, a pionat's front).
    fn sonar_array_flags(&self) -> u16 {
        match self.sonar.discs() {
            _ if !self.session.sonar_enabled() => 0,
            0 => 0,
            1..=8 => 0b0010,
            _ => 0b0110,
        }
    }

    fn fire_sonar(&mut self) {
        if !self.session.is_open() || !self.session.sonar_enabled() {
            return;
        }
        let echo = {
            let world = self.world.lock();
            self.sonar.fire(&world.truth(), world.obstacles())
        };
        let Some(echo) = echo else { return };
        self.stats.lock().unwrap_or_else(|p| p.into_inner()).sonar_firings += 1;
        let range = (echo.range_m * 1000.0 / self.settings.model.params().range_conv)
            .round()
            .clamp(0.0, 65535.0) as u16;
        self.sonar_readings.retain(|r| r.disc != echo.disc);
        self.sonar_readings.push(SonarReading { disc: echo.disc, range });
    }

    fn sip_cycle(&mut self) {
        if !self.session.is_open() {
            return;
        }
        if self.session.gyro_enabled() && !self.gyro_readings.is_empty() {
            let packet = GyroPacket {
                readings: std::mem::take(&mut self.gyro_readings),
            };
            if self.session.send_gyro(&packet).is_ok() {
                self.stats.lock().unwrap_or_else(|p| p.into_inner()).gyro_packets_sent += 1;
            }
        }
        let units = self.settings.model.units();
        let (sip, encoder) = {
            let world = self.world.lock();
            let snapshot = world.encoder_snapshot();
            if snapshot.t > self.last_snapshot.t {
                self.last_speeds = wheel_speeds(&self.last_snapshot, &snapshot, world.settings().quantization_mm_s);
                self.last_snapshot = snapshot;
            }
            let speeds = self.last_speeds;
            let raw = world.odometry().raw(&units);
            let to_vel = |mm_s: f64| (mm_s / units.vel_mm_s).round().clamp(-32767.0, 32767.0) as i16;
            let controller = world.controller();
            let rot_vel_deg_s = ((speeds.right - speeds.left) / (world.settings().axle_m * 1000.0)).to_degrees();
            let battery = self.settings.battery_decivolts;
            let sip = StandardSip {
                moving: controller.moving(),
                x: raw.x,
                y: raw.y,
                th: raw.theta,
                left_vel: to_vel(speeds.left),
                right_vel: to_vel(speeds.right),
                battery,
                flags: u16::from(controller.enabled()) | self.sonar_array_flags(),
                sonar: std::mem::take(&mut self.sonar_readings),
                digin: 0xFF,
                tail: SipTail {
                    battery_x10: Some(u16::from(battery)),
                    charge_state: Some(0),
                    rot_vel: Some((rot_vel_deg_s * 10.0).round().clamp(-32767.0, 32767.0) as i16),
                    fault_flags: Some(0),
                    lat_vel: Some(0),
                    // No temperature sensor, as AMRISim reports it.
                    temperature: Some(-127),
                    state_of_charge: Some(0),
                    ..SipTail::default()
                },
                ..StandardSip::default()
            };
            let (l, r) = world.odometry().ticks(&units);
            (sip, EncoderPacket { left: l, right: r })
        };
        if self.session.send_sip(&sip).is_ok() {
            self.stats.lock().unwrap_or_else(|p| p.into_inner()).sips_sent += 1;
        }
        if self.session.encoder_mode() != EncoderMode::Off && self.session.send_encoder(&encoder).is_ok() {
            self.stats
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .encoder_packets_sent += 1;
        }
    }

    fn flush_output(&mut self) {
        while let Some(bytes) = self.session.poll_transmit() {
            self.write_raw(&bytes);
        }
    }

    /// Writes what the line takes now; the rest is dropped and counted, as a UART drops what overflows its buffer.
    fn write_raw(&mut self, bytes: &[u8]) {
        let dropped = self.line.write(bytes);
        if dropped > 0 {
            self.stats.lock().unwrap_or_else(|p| p.into_inner()).dropped_bytes += dropped;
        }
    }

    fn publish_stats(&mut self) {
        let d = self.session.decoder_stats();
        let open = self.session.is_open();
        let stopped = self.world.lock().controller().watchdog_stopped();
        let mut s = self.stats.lock().unwrap_or_else(|p| p.into_inner());
        s.rejected_frames = d.rejects();
        s.skipped_bytes = d.skipped_bytes;
        s.open = open;
        s.watchdog_stopped = stopped;
    }
}

/// The CONFIG packet the emulated firmware answers with: its FLASH settings and current limits, every field of the
/// newest firmware's packet present.
pub fn config_packet(settings: &RobotEmulatorSettings, limits: &MotionLimits) -> ConfigPacket {
    let u16_of = |v: f64| v.round().clamp(0.0, 65535.0) as u16;
    let params = settings.model.params();
    let discs = params.sonar.len();
    ConfigPacket {
        robot_type: Some("Pioneer".into()),
        subtype: Some(settings.model.subclass().into()),
        serial_number: Some("EMU0001".into()),
        four_motors: Some(0),
        rot_vel_top: Some(u16_of(limits.max_rot_vel)),
        trans_vel_top: Some(u16_of(limits.max_vel)),
        rot_acc_top: Some(u16_of(limits.rot_accel)),
        trans_acc_top: Some(u16_of(limits.accel)),
        pwm_max: Some(500),
        name: Some(settings.name.clone()),
        sip_cycle_ms: Some(settings.sip_cycle.as_millis().min(255) as u8),
        host_baud: Some(0),
        aux1_baud: Some(0),
        has_gripper: Some(0),
        front_sonar: Some(u16::from(discs > 0)),
        rear_sonar: Some(u8::from(discs > 8)),
        low_battery: Some(110),
        rev_count: Some(0),
        watchdog_ms: Some(settings.watchdog.as_millis().min(65535) as u16),
        normal_motor_packets: Some(0),
        stall_pwm: Some(0),
        stall_wait_ms: Some(0),
        joy_vel: Some(0),
        joy_rot_vel: Some(0),
        rot_vel_max: Some(u16_of(limits.max_rot_vel)),
        trans_vel_max: Some(u16_of(limits.max_vel)),
        rot_accel: Some(u16_of(limits.rot_accel)),
        rot_decel: Some(u16_of(limits.rot_decel)),
        rot_kp: Some(0),
        rot_kv: Some(0),
        rot_ki: Some(0),
        trans_accel: Some(u16_of(limits.accel)),
        trans_decel: Some(u16_of(limits.decel)),
        trans_kp: Some(0),
        trans_kv: Some(0),
        trans_ki: Some(0),
        front_bumps: Some(0),
        rear_bumps: Some(0),
        charger_type: Some(0),
        sonar_cycle: Some(settings.sonar.cycle_ms.min(255) as u8),
        // Not 2, so ARIA keeps the baud rate instead of trying HOSTBAUD.
        reset_baud: Some(0),
        // An analog gyro the client reads through GYROpac.
        gyro_type: Some(1),
        drift_factor: Some(0),
        aux2_baud: Some(0),
        aux3_baud: Some(0),
        ticks_per_mm: Some(u16_of(1.0 / settings.model.units().dist_mm)),
        shutdown_voltage: Some(0),
        firmware_version: Some("locd-emu".into()),
        // The firmware does not integrate the gyro (type 1), so it has no calibration for it.
        gyro_cw: Some(0),
        gyro_ccw: Some(0),
        kinematics_delay_ms: Some(0),
        // A skid-steer base has no lateral motion.
        lat_vel_top: Some(0),
        lat_acc_top: Some(0),
        lat_vel_max: Some(0),
        lat_accel: Some(0),
        lat_decel: Some(0),
        charge_threshold: Some(0),
        pdb_port: Some(0),
        gyro_rate_limit: Some(0),
        high_temp_shutdown: Some(85),
        power_bits: Some(0),
        battery_type: Some(0),
        soc_low: Some(0),
        soc_shutdown: Some(0),
        bootloader_version: Some("locd-emu".into()),
        config_flags: Some(0),
        gyro_fw_version: Some(0),
        trailing: Vec::new(),
    }
}

async fn sleep_until_opt(at: Option<Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use p2os::{Decoder, Frame};

    #[test]
    fn the_config_packet_carries_every_field_to_the_gyro_firmware_version() {
        let settings = RobotEmulatorSettings {
            model: RobotModel::P2at,
            ..RobotEmulatorSettings::default()
        };
        let sent = config_packet(&settings, &MotionLimits::default());
        let mut d = Decoder::new();
        d.push(&sent.encode().unwrap());
        let frame: Frame = d.next_frame().unwrap();
        let c = ConfigPacket::decode(&frame).unwrap();
        assert_eq!(c, sent);
        assert!(c.trailing.is_empty());
        assert_eq!(c.robot_type.as_deref(), Some("Pioneer"));
        assert_eq!(c.subtype.as_deref(), Some("p2at"));
        assert_eq!(c.serial_number.as_deref(), Some("EMU0001"));
        assert_eq!(c.four_motors, Some(0));
        assert_eq!((c.rot_vel_top, c.trans_vel_top), (Some(100), Some(500)));
        assert_eq!(
            (c.rot_acc_top, c.trans_acc_top, c.pwm_max),
            (Some(100), Some(300), Some(500))
        );
        assert_eq!(c.name.as_deref(), Some("locd-emu"));
        assert_eq!(
            (c.sip_cycle_ms, c.host_baud, c.aux1_baud),
            (Some(100), Some(0), Some(0))
        );
        assert_eq!(
            (c.has_gripper, c.front_sonar, c.rear_sonar),
            (Some(0), Some(1), Some(1))
        );
        assert_eq!(
            (c.low_battery, c.rev_count, c.watchdog_ms),
            (Some(110), Some(0), Some(2000))
        );
        assert_eq!(
            (c.normal_motor_packets, c.stall_pwm, c.stall_wait_ms),
            (Some(0), Some(0), Some(0))
        );
        assert_eq!((c.joy_vel, c.joy_rot_vel), (Some(0), Some(0)));
        assert_eq!((c.rot_vel_max, c.trans_vel_max), (Some(100), Some(500)));
        assert_eq!((c.rot_accel, c.rot_decel), (Some(100), Some(100)));
        assert_eq!((c.rot_kp, c.rot_kv, c.rot_ki), (Some(0), Some(0), Some(0)));
        assert_eq!((c.trans_accel, c.trans_decel), (Some(300), Some(300)));
        assert_eq!((c.trans_kp, c.trans_kv, c.trans_ki), (Some(0), Some(0), Some(0)));
        assert_eq!(
            (c.front_bumps, c.rear_bumps, c.charger_type),
            (Some(0), Some(0), Some(0))
        );
        assert_eq!((c.sonar_cycle, c.reset_baud, c.gyro_type), (Some(40), Some(0), Some(1)));
        assert_eq!((c.drift_factor, c.aux2_baud, c.aux3_baud), (Some(0), Some(0), Some(0)));
        // 1.32 mm per tick on a p2at.
        assert_eq!((c.ticks_per_mm, c.shutdown_voltage), (Some(1), Some(0)));
        assert_eq!(c.firmware_version.as_deref(), Some("locd-emu"));
        assert_eq!(
            (c.gyro_cw, c.gyro_ccw, c.kinematics_delay_ms),
            (Some(0), Some(0), Some(0))
        );
        assert_eq!(
            (c.lat_vel_top, c.lat_acc_top, c.lat_vel_max, c.lat_accel, c.lat_decel),
            (Some(0), Some(0), Some(0), Some(0), Some(0))
        );
        assert_eq!(
            (c.charge_threshold, c.pdb_port, c.gyro_rate_limit),
            (Some(0), Some(0), Some(0))
        );
        assert_eq!(
            (c.high_temp_shutdown, c.power_bits, c.battery_type),
            (Some(85), Some(0), Some(0))
        );
        assert_eq!((c.soc_low, c.soc_shutdown), (Some(0), Some(0)));
        assert_eq!(c.bootloader_version.as_deref(), Some("locd-emu"));
        assert_eq!((c.config_flags, c.gyro_fw_version), (Some(0), Some(0)));
        // A pionat has only its front array.
        let pionat = config_packet(&RobotEmulatorSettings::default(), &MotionLimits::default());
        assert_eq!((pionat.front_sonar, pionat.rear_sonar), (Some(1), Some(0)));
    }
}
