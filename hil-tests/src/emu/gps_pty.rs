//! The emulated NovAtel receiver ([`GpsReceiver`]) on a pseudo-terminal, with its truth from the shared world.
//!
//! Every few milliseconds it polls the receiver with the world's time and true state and writes the due logs;
//! command bytes from the client go to the receiver and its answers come back. Output that the client does not
//! read is dropped (a serial line does not queue for an absent listener). Unplugging closes the pty but keeps the
//! receiver's logging configuration, as a real receiver keeps it when its cable is pulled.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{mpsc, oneshot};
use tokio::time::MissedTickBehavior;

use crate::emu::gps_receiver::GpsReceiver;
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
    Unplug(oneshot::Sender<()>),
    Replug(oneshot::Sender<std::io::Result<()>>),
    Zones(Vec<GpsZone>),
}

/// Controls a running GPS emulator.
#[derive(Clone)]
pub struct GpsEmulatorHandle {
    control: mpsc::Sender<Control>,
    stats: Arc<Mutex<GpsEmulatorStats>>,
}

impl GpsEmulatorHandle {
    pub fn stats(&self) -> GpsEmulatorStats {
        self.stats.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Pull the cable: the pty and its symlink go away.
    pub async fn unplug(&self) {
        let (tx, rx) = oneshot::channel();
        if self.control.send(Control::Unplug(tx)).await.is_ok() {
            let _ = rx.await;
        }
    }

    /// Plug it back in: a new pty behind the same symlink.
    pub async fn replug(&self) -> std::io::Result<()> {
        let (tx, rx) = oneshot::channel();
        let gone = || std::io::Error::other("gps emulator has stopped");
        self.control.send(Control::Replug(tx)).await.map_err(|_| gone())?;
        rx.await.map_err(|_| gone())?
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
    device: PtyDevice,
    stats: Arc<Mutex<GpsEmulatorStats>>,
}

impl GpsEmulator {
    pub fn new(receiver: GpsReceiver, world: SharedWorld, device: PtyDevice) -> GpsEmulator {
        GpsEmulator {
            receiver,
            world,
            device,
            stats: Arc::default(),
        }
    }

    /// Runs the emulator on the current tokio runtime until the handle and the task are dropped or aborted.
    pub fn spawn(self) -> (GpsEmulatorHandle, tokio::task::JoinHandle<()>) {
        let (tx, rx) = mpsc::channel(4);
        let handle = GpsEmulatorHandle {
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
                read = self.device.read(&mut buf), if self.device.is_open() => match read {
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
                ctl = control.recv() => match ctl {
                    Some(Control::Unplug(done)) => {
                        self.device.close();
                        let _ = done.send(());
                    }
                    Some(Control::Replug(done)) => {
                        let _ = done.send(self.device.recreate());
                    }
                    Some(Control::Zones(z)) => self.receiver.set_zones(z),
                    None => return,
                },
            }
            self.stats.lock().unwrap_or_else(|p| p.into_inner()).active_logs = self.receiver.active_logs().len();
        }
    }

    fn write(&mut self, bytes: &[u8]) {
        let mut written = 0;
        if self.device.is_open() {
            while written < bytes.len() {
                match self.device.try_write(&bytes[written..]) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => written += n,
                }
            }
        }
        let mut s = self.stats.lock().unwrap_or_else(|p| p.into_inner());
        s.bytes_sent += written as u64;
        s.dropped_bytes += (bytes.len() - written) as u64;
    }
}
