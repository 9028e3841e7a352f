//! The gyro ADC board on a pseudo-terminal (`DIR/gyro` in `locd-emu`), sampling the world's true yaw rate.
//!
//! A real board keeps streaming whether or not anyone listens, and a serial line drops what nobody reads: bytes the
//! pty cannot take are discarded and counted, so an absent or slow client never stalls the board's clock.

use crate::emu::gyro_board::{BoardFaults, BoardStats, GyroBoard, GyroBoardParams};
use crate::emu::line::{LineHandle, SerialLine};
use crate::pty::PtyDevice;
use crate::world::SharedWorld;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::time::Instant;

/// Controls a running gyro emulator and reads what it did.
#[derive(Clone)]
pub struct GyroEmulatorHandle {
    line: LineHandle,
    board: Arc<Mutex<GyroBoard>>,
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

    /// Changes the board's own faults (dropped, corrupted, overrun frames) while it runs; the line's are on
    /// [`GyroEmulatorHandle::line`].
    pub fn set_faults(&self, change: impl FnOnce(&mut BoardFaults)) {
        change(self.board().faults_mut());
    }

    /// Bytes the pty could not take (no client reading, or unplugged).
    pub fn dropped_bytes(&self) -> u64 {
        self.line.stats().bytes_dropped
    }

    /// The serial line: unplug, replug, line faults (the board itself keeps running meanwhile).
    pub fn line(&self) -> &LineHandle {
        &self.line
    }
}

/// The board emulator bound to a pty and the world.
pub struct GyroEmulator {
    board: Arc<Mutex<GyroBoard>>,
    world: SharedWorld,
    line: SerialLine,
    handle: LineHandle,
    epoch: Instant,
}

impl GyroEmulator {
    /// A board with `params` on `device`, sampling `world`. Board time 0 is now.
    pub fn new(params: GyroBoardParams, world: SharedWorld, device: PtyDevice) -> GyroEmulator {
        let (line, handle) = SerialLine::new(device, params.seed ^ 0x11e);
        GyroEmulator {
            line,
            handle,
            board: Arc::new(Mutex::new(GyroBoard::new(params))),
            world,
            epoch: Instant::now(),
        }
    }

    /// Starts the emulator on the current tokio runtime; it runs until the task is aborted.
    pub fn spawn(self) -> (GyroEmulatorHandle, tokio::task::JoinHandle<()>) {
        let handle = GyroEmulatorHandle {
            line: self.handle.clone(),
            board: self.board.clone(),
        };
        (handle, tokio::spawn(self.run()))
    }

    fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    async fn run(mut self) {
        let mut buf = [0u8; 256];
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
                read = self.line.read(&mut buf), if self.line.is_open() => match read {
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
                ctl = self.line.next_control() => self.line.apply(ctl),
            }
        }
    }

    fn send(&mut self, bytes: &[u8]) {
        // What the line cannot take is dropped and counted in its stats.
        self.line.write(bytes);
    }
}
