//! The gyro ADC board on a pseudo-terminal (`DIR/gyro` in `locd-emu`), sampling the world's true yaw rate.
//!
//! A real board keeps streaming whether or not anyone listens, and a serial line drops what nobody reads: bytes the
//! pty cannot take are discarded and counted, so an absent or slow client never stalls the board's clock.

use crate::emu::gyro_board::{BoardFaults, BoardStats, GyroBoard, GyroBoardParams};
use crate::pty::PtyDevice;
use crate::world::SharedWorld;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;

enum Control {
    Unplug(oneshot::Sender<()>),
    Replug(oneshot::Sender<std::io::Result<()>>),
}

/// Controls a running gyro emulator and reads what it did.
#[derive(Clone)]
pub struct GyroEmulatorHandle {
    control: mpsc::Sender<Control>,
    board: Arc<Mutex<GyroBoard>>,
    dropped_bytes: Arc<AtomicU64>,
}

impl GyroEmulatorHandle {
    fn board(&self) -> MutexGuard<'_, GyroBoard> {
        self.board.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// What the board sent, dropped and corrupted so far.
    pub fn stats(&self) -> BoardStats {
        self.board().stats()
    }

    /// Whether the board is streaming (a client sent START and no STOP since).
    pub fn is_streaming(&self) -> bool {
        self.board().is_streaming()
    }

    /// The emulated sensor's bias now, deg/s: what the daemon's bias estimate is judged against.
    pub fn true_bias_dps(&self) -> f64 {
        self.board().sensor().true_bias_dps()
    }

    /// Changes the board's faults (drop, corrupt, overrun, silence) while it runs.
    pub fn set_faults(&self, change: impl FnOnce(&mut BoardFaults)) {
        change(self.board().faults_mut());
    }

    /// Bytes the pty could not take (no client reading, or unplugged).
    pub fn dropped_bytes(&self) -> u64 {
        self.dropped_bytes.load(Ordering::Relaxed)
    }

    /// Pulls the cable: the pty is closed and the link removed (the board itself keeps running).
    pub async fn unplug(&self) {
        let (tx, rx) = oneshot::channel();
        if self.control.send(Control::Unplug(tx)).await.is_ok() {
            let _ = rx.await;
        }
    }

    /// Plugs it back in: a new pty behind the same link.
    pub async fn replug(&self) -> std::io::Result<()> {
        let stopped = || std::io::Error::other("gyro emulator has stopped");
        let (tx, rx) = oneshot::channel();
        self.control.send(Control::Replug(tx)).await.map_err(|_| stopped())?;
        rx.await.map_err(|_| stopped())?
    }
}

/// The board emulator bound to a pty and the world.
pub struct GyroEmulator {
    board: Arc<Mutex<GyroBoard>>,
    world: SharedWorld,
    device: PtyDevice,
    dropped_bytes: Arc<AtomicU64>,
    epoch: Instant,
}

impl GyroEmulator {
    /// A board with `params` on `device`, sampling `world`. Board time 0 is now.
    pub fn new(params: GyroBoardParams, world: SharedWorld, device: PtyDevice) -> GyroEmulator {
        GyroEmulator {
            board: Arc::new(Mutex::new(GyroBoard::new(params))),
            world,
            device,
            dropped_bytes: Arc::default(),
            epoch: Instant::now(),
        }
    }

    /// Starts the emulator on the current tokio runtime; it runs until the task is aborted.
    pub fn spawn(self) -> (GyroEmulatorHandle, tokio::task::JoinHandle<()>) {
        let (tx, rx) = mpsc::channel(4);
        let handle = GyroEmulatorHandle {
            control: tx,
            board: self.board.clone(),
            dropped_bytes: self.dropped_bytes.clone(),
        };
        (handle, tokio::spawn(self.run(rx)))
    }

    fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    async fn run(mut self, mut control: mpsc::Receiver<Control>) {
        let mut buf = [0u8; 256];
        let mut controlled = true;
        loop {
            let now = self.now();
            let truth = self.world.truth();
            let (out, next) = {
                let mut board = self.board.lock().unwrap_or_else(|p| p.into_inner());
                (board.poll(now, &truth), board.next_event_time())
            };
            self.send(&out);
            // The world's truth changes even when the board is idle; with nothing scheduled, look again soon.
            let wake = self.epoch + Duration::from_secs_f64(next.unwrap_or(now + 0.1).max(now));
            tokio::select! {
                read = self.device.read(&mut buf), if self.device.is_open() => match read {
                    Ok(n) => {
                        let now = self.now();
                        self.board.lock().unwrap_or_else(|p| p.into_inner()).receive(now, &buf[..n]);
                    }
                    Err(e) => {
                        // With the emulator's own slave fd open the master does not fail; if it does, back off
                        // rather than spin.
                        tracing::warn!("gyro pty read: {e}");
                        tokio::time::sleep(Duration::from_millis(100)).await;
                    }
                },
                _ = tokio::time::sleep_until(wake) => {}
                ctl = control.recv(), if controlled => match ctl {
                    Some(Control::Unplug(done)) => {
                        self.device.close();
                        let _ = done.send(());
                    }
                    Some(Control::Replug(done)) => {
                        let _ = done.send(self.device.recreate());
                    }
                    None => controlled = false,
                },
            }
        }
    }

    fn send(&mut self, bytes: &[u8]) {
        let mut written = 0;
        if self.device.is_open() {
            while written < bytes.len() {
                match self.device.try_write(&bytes[written..]) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => written += n,
                }
            }
        }
        if written < bytes.len() {
            self.dropped_bytes
                .fetch_add((bytes.len() - written) as u64, Ordering::Relaxed);
        }
    }
}
