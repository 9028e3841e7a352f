//! The emulated NovAtel receiver ([`GpsReceiver`]) on a pseudo-terminal, with its truth from the shared world.
//!
//! Every few milliseconds it polls the receiver with the world's time and true state and writes the due logs;
//! command bytes from the client go to the receiver and its answers come back. Output that the client does not
//! read is dropped (a serial line does not queue for an absent listener). Unplugging closes the pty but keeps the
//! receiver's logging configuration, as a real receiver keeps it when its cable is pulled.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::mpsc;
use tokio::time::MissedTickBehavior;

use crate::emu::gps_receiver::GpsReceiver;
use crate::emu::line::{LineHandle, SerialLine};
use crate::geo_frame::GpsZone;
use crate::pty::PtyDevice;
use crate::world::SharedWorld;

/// How often the emulator polls its receiver for due logs.
pub const POLL_INTERVAL: Duration = Duration::from_millis(5);

/// Counters an emulator test can check.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct GpsEmulatorStats {
    /// Bytes received from the client.
    pub bytes_received: u64,
    /// Bytes written to the client.
    pub bytes_sent: u64,
    /// Bytes dropped because the client was not reading (or the pty was unplugged).
    pub dropped_bytes: u64,
    /// Logs scheduled now.
    pub active_logs: usize,
}

enum Control {
    Zones(Vec<GpsZone>),
    Command(String),
}

/// Controls a running GPS emulator.
#[derive(Clone)]
pub struct GpsEmulatorHandle {
    line: LineHandle,
    control: mpsc::Sender<Control>,
    stats: Arc<Mutex<GpsEmulatorStats>>,
}

impl GpsEmulatorHandle {
    pub fn stats(&self) -> GpsEmulatorStats {
        self.stats.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The serial line: unplug, replug, line faults. The receiver keeps its logging configuration when
    /// unplugged, as a real one does.
    pub fn line(&self) -> &LineHandle {
        &self.line
    }

    /// Runs a command line as if typed at the receiver's console (a saved configuration, another host); its
    /// answer goes out on the line.
    pub async fn command(&self, line: &str) {
        let _ = self.control.send(Control::Command(format!("{line}\r\n"))).await;
    }

    /// Replace the zones where reception degrades or fails.
    pub async fn set_zones(&self, zones: Vec<GpsZone>) {
        let _ = self.control.send(Control::Zones(zones)).await;
    }
}

/// The receiver on a pty.
pub struct GpsEmulator {
    receiver: GpsReceiver,
    world: SharedWorld,
    line: SerialLine,
    handle: LineHandle,
    stats: Arc<Mutex<GpsEmulatorStats>>,
}

impl GpsEmulator {
    pub fn new(receiver: GpsReceiver, world: SharedWorld, device: PtyDevice) -> GpsEmulator {
        let (line, handle) = SerialLine::new(device, 0x6e55);
        GpsEmulator {
            line,
            handle,
            receiver,
            world,
            stats: Arc::default(),
        }
    }

    /// Runs the emulator on the current tokio runtime until the handle and the task are dropped or aborted.
    pub fn spawn(self) -> (GpsEmulatorHandle, tokio::task::JoinHandle<()>) {
        let (tx, rx) = mpsc::channel(4);
        let handle = GpsEmulatorHandle {
            line: self.handle.clone(),
            control: tx,
            stats: self.stats.clone(),
        };
        (handle, tokio::spawn(self.run(rx)))
    }

    async fn run(mut self, mut control: mpsc::Receiver<Control>) {
        let mut tick = tokio::time::interval(POLL_INTERVAL);
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut buf = [0u8; 512];
        loop {
            tokio::select! {
                read = self.line.read(&mut buf), if self.line.is_open() => match read {
                    Ok(n) => {
                        self.stats.lock().unwrap_or_else(|p| p.into_inner()).bytes_received += n as u64;
                        let answer = self.receiver.receive(&buf[..n]);
                        self.write(&answer);
                    }
                    Err(e) => {
                        tracing::warn!("gps pty read: {e}");
                        tokio::time::sleep(Duration::from_millis(100)).await;
                    }
                },
                _ = tick.tick() => {
                    let (t, truth) = {
                        let w = self.world.lock();
                        (w.time(), w.truth())
                    };
                    let out = self.receiver.poll(t, &truth);
                    self.write(&out);
                }
                ctl = self.line.next_control() => self.line.apply(ctl),
                ctl = control.recv() => match ctl {
                    Some(Control::Zones(z)) => self.receiver.set_zones(z),
                    Some(Control::Command(line)) => {
                        let answer = self.receiver.receive(line.as_bytes());
                        self.write(&answer);
                    }
                    None => return,
                },
            }
            self.stats.lock().unwrap_or_else(|p| p.into_inner()).active_logs = self.receiver.active_logs().len();
        }
    }

    fn write(&mut self, bytes: &[u8]) {
        let dropped = self.line.write(bytes);
        let mut s = self.stats.lock().unwrap_or_else(|p| p.into_inner());
        s.bytes_sent += bytes.len() as u64 - dropped;
        s.dropped_bytes += dropped;
    }
}
