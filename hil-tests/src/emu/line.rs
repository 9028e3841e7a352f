//! The emulator's end of a serial line, the same for every emulated device: the pty, a fault injector on what the
//! device writes (and on what it hears), and the cable (unplug, replug), controlled through one [`LineHandle`].
//!
//! Faults act on the byte stream, below any protocol, so one injector serves the Pioneer, the gyro board and the
//! NovAtel alike:
//! - garbage: before a write, with a given probability, a burst of random bytes (any value: stray sync bytes,
//!   letters, CR and LF);
//! - bit errors: every bit written flips with a given probability (a bit-error rate);
//! - a cut: half of the next write goes out, then the device is silent for good, its port still open;
//! - silence: nothing written goes out while set;
//! - deafness: what the client writes is ignored until a given instant (a device slow to come up);
//! - slowness: until a given instant, what the client writes reaches the device only after a delay, so every
//!   answer comes that much late (a device still busy booting, a slow firmware).
//!
//! Bytes the pty does not take at once are dropped, as a UART drops what nobody reads, so a device never stalls
//! on an absent client.

use std::io;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Geometric};
use tokio::sync::{mpsc, oneshot};

use crate::pty::PtyDevice;

/// Line faults to inject; all off by default.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LineFaults {
    /// Chance per write that a burst of garbage goes out before it.
    pub garbage_probability: f64,
    /// Longest garbage burst, bytes (each burst is 1 to this many; 8 when 0).
    pub garbage_max: usize,
    /// Probability that any one bit written is flipped.
    pub bit_error_rate: f64,
    /// Send half of the next non-empty write, then go silent (sets `silent`).
    pub cut_next_write: bool,
    /// Everything written is swallowed while set.
    pub silent: bool,
    /// What the client writes is ignored until then.
    pub deaf_until: Option<Instant>,
    /// Until then, what the client writes reaches the device [`LineFaults::input_delay`] late.
    pub slow_until: Option<Instant>,
    /// How late input reaches the device while it is slow.
    pub input_delay: Duration,
    /// Bytes to send as they are ahead of the next write (a frame with a bad checksum, half a frame...).
    pub inject: Vec<u8>,
}

/// What the injector did, for tests to compare with what the daemon counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LineFaultStats {
    /// Non-empty writes the device made.
    pub writes: u64,
    /// Bytes the device wrote.
    pub bytes_written: u64,
    /// Bytes that went out on the line (garbage included, swallowed and dropped bytes not).
    pub bytes_sent: u64,
    pub garbage_bursts: u64,
    pub garbage_bytes: u64,
    /// Bytes sent from [`LineFaults::inject`].
    pub bytes_injected: u64,
    pub bits_flipped: u64,
    /// Writes with at least one flipped bit.
    pub writes_corrupted: u64,
    /// Frames cut in half (then silence).
    pub cuts: u64,
    /// Bytes swallowed by silence or a cut.
    pub bytes_silenced: u64,
    /// Client bytes ignored while deaf.
    pub input_ignored: u64,
    /// Client bytes handed to the device late while it was slow.
    pub input_delayed: u64,
    /// Bytes the pty did not take (nobody reading, or unplugged).
    pub bytes_dropped: u64,
}

/// The fault injector: bytes a device writes in, bytes for the line out. No I/O.
#[derive(Debug)]
pub struct LineFaultInjector {
    faults: LineFaults,
    stats: LineFaultStats,
    rng: StdRng,
    /// Bits still to pass before the next bit error.
    bits_to_next_error: Option<u64>,
}

/// An injector shared between the device's loop and whoever sets its faults.
pub type SharedLineFaults = Arc<Mutex<LineFaultInjector>>;

impl LineFaultInjector {
    /// A fault-free injector shared behind a mutex: the device's loop applies it, its handle changes it.
    pub fn shared(seed: u64) -> SharedLineFaults {
        Arc::new(Mutex::new(LineFaultInjector::new(seed)))
    }

    pub fn new(seed: u64) -> Self {
        LineFaultInjector {
            faults: LineFaults::default(),
            stats: LineFaultStats::default(),
            rng: StdRng::seed_from_u64(seed),
            bits_to_next_error: None,
        }
    }

    pub fn faults(&self) -> &LineFaults {
        &self.faults
    }

    /// Changes the faults; a new bit-error rate takes effect at once.
    pub fn set(&mut self, change: impl FnOnce(&mut LineFaults)) {
        let ber = self.faults.bit_error_rate;
        change(&mut self.faults);
        if self.faults.bit_error_rate != ber {
            self.bits_to_next_error = None;
        }
    }

    pub fn stats(&self) -> LineFaultStats {
        self.stats
    }

    /// Whether client bytes arriving at `now` are heard; counts those that are not.
    pub fn hears(&mut self, now: Instant, bytes: usize) -> bool {
        let deaf = self.faults.deaf_until.is_some_and(|until| now < until);
        if deaf {
            self.stats.input_ignored += bytes as u64;
        }
        !deaf
    }

    /// When client bytes arriving at `now` reach the device: `now`, or later while it is slow (counted).
    pub fn hand_over_at(&mut self, now: Instant, bytes: usize) -> Instant {
        match self.faults.slow_until {
            Some(until) if now < until => {
                self.stats.input_delayed += bytes as u64;
                now + self.faults.input_delay
            }
            _ => now,
        }
    }

    /// What goes out on the line for a write of `bytes`.
    pub fn apply(&mut self, bytes: &[u8]) -> Vec<u8> {
        if bytes.is_empty() {
            return Vec::new();
        }
        self.stats.writes += 1;
        self.stats.bytes_written += bytes.len() as u64;
        if self.faults.silent {
            self.stats.bytes_silenced += bytes.len() as u64;
            return Vec::new();
        }
        let mut out = std::mem::take(&mut self.faults.inject);
        self.stats.bytes_injected += out.len() as u64;
        if self.chance(self.faults.garbage_probability) {
            let max = if self.faults.garbage_max == 0 {
                8
            } else {
                self.faults.garbage_max
            };
            let n = self.rng.random_range(1..=max);
            out.extend((0..n).map(|_| self.rng.random::<u8>()));
            self.stats.garbage_bursts += 1;
            self.stats.garbage_bytes += n as u64;
        }
        let mut payload = bytes;
        if self.faults.cut_next_write {
            // Half, so the cut falls inside a frame, however the device groups its frames into writes.
            let keep = (bytes.len() / 2).max(1).min(bytes.len() - 1);
            payload = &bytes[..keep];
            self.stats.cuts += 1;
            self.stats.bytes_silenced += (bytes.len() - keep) as u64;
            self.faults.cut_next_write = false;
            self.faults.silent = true;
        }
        let start = out.len();
        out.extend_from_slice(payload);
        if self.flip_bits(&mut out[start..]) > 0 {
            self.stats.writes_corrupted += 1;
        }
        out
    }

    /// Flips bits of `bytes` at the bit-error rate; how many.
    fn flip_bits(&mut self, bytes: &mut [u8]) -> u64 {
        let p = self.faults.bit_error_rate;
        if p <= 0.0 {
            return 0;
        }
        let Ok(gaps) = Geometric::new(p.min(1.0)) else {
            return 0;
        };
        let total = bytes.len() as u64 * 8;
        let mut at = 0u64;
        let mut flipped = 0;
        loop {
            let gap = match self.bits_to_next_error.take() {
                Some(g) => g,
                None => gaps.sample(&mut self.rng),
            };
            if at + gap >= total {
                self.bits_to_next_error = Some(at + gap - total);
                return flipped;
            }
            at += gap;
            bytes[(at / 8) as usize] ^= 1 << (at % 8);
            flipped += 1;
            self.stats.bits_flipped += 1;
            at += 1;
        }
    }

    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.random_bool(p.min(1.0))
    }
}

enum PlugControl {
    Unplug(oneshot::Sender<()>),
    Replug(oneshot::Sender<io::Result<()>>),
}

/// An unplug or replug waiting to be carried out by [`SerialLine::apply`].
pub struct LineControl(PlugControl);

/// Controls an emulated device's line from a test or `locd-emu`: the cable and the faults.
#[derive(Clone)]
pub struct LineHandle {
    control: mpsc::Sender<PlugControl>,
    injector: Arc<Mutex<LineFaultInjector>>,
}

impl LineHandle {
    fn injector(&self) -> MutexGuard<'_, LineFaultInjector> {
        self.injector.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Pulls the cable: the pty is closed and the link removed (the device itself keeps running).
    pub async fn unplug(&self) {
        let (tx, rx) = oneshot::channel();
        if self.control.send(PlugControl::Unplug(tx)).await.is_ok() {
            let _ = rx.await;
        }
    }

    /// Plugs it back in: a new pty behind the same link.
    pub async fn replug(&self) -> io::Result<()> {
        let stopped = || io::Error::other("the emulated device has stopped");
        let (tx, rx) = oneshot::channel();
        self.control
            .send(PlugControl::Replug(tx))
            .await
            .map_err(|_| stopped())?;
        rx.await.map_err(|_| stopped())?
    }

    /// Changes the line's faults while the device runs.
    pub fn set_faults(&self, change: impl FnOnce(&mut LineFaults)) {
        self.injector().set(change);
    }

    /// What the injector did so far.
    pub fn stats(&self) -> LineFaultStats {
        self.injector().stats()
    }
}

/// The device's end of the line. The emulator writes and reads through it and serves [`SerialLine::serve_control`]
/// in its event loop.
pub struct SerialLine {
    device: PtyDevice,
    /// Behind an async mutex so the emulator can wait for a control while a read of the same line is pending.
    control: tokio::sync::Mutex<Option<mpsc::Receiver<PlugControl>>>,
    injector: Arc<Mutex<LineFaultInjector>>,
    /// Input read from the pty but not yet handed to the device (slowness), with when it is due. Kept here, not in
    /// the read future, so a read cancelled by the emulator's `select!` loses nothing.
    held: Mutex<Option<(Instant, Vec<u8>)>>,
}

impl SerialLine {
    /// A line on `device`, its faults seeded with `seed`, and the handle that controls it.
    pub fn new(device: PtyDevice, seed: u64) -> (SerialLine, LineHandle) {
        let (tx, rx) = mpsc::channel(4);
        let injector = LineFaultInjector::shared(seed);
        let handle = LineHandle {
            control: tx,
            injector: injector.clone(),
        };
        (
            SerialLine {
                device,
                control: tokio::sync::Mutex::new(Some(rx)),
                injector,
                held: Mutex::new(None),
            },
            handle,
        )
    }

    fn injector(&self) -> MutexGuard<'_, LineFaultInjector> {
        self.injector.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Whether the cable is in.
    pub fn is_open(&self) -> bool {
        self.device.is_open()
    }

    /// The pty itself.
    pub fn device(&self) -> &PtyDevice {
        &self.device
    }

    /// Waits for bytes from the client that the device hears (those arriving while it is deaf are dropped).
    /// Cancel-safe: input held back by slowness stays held until a later read hands it over.
    pub async fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        loop {
            let due = self
                .held
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .as_ref()
                .map(|(due, _)| *due);
            if let Some(due) = due {
                tokio::time::sleep_until(due.into()).await;
                let mut held = self.held.lock().unwrap_or_else(|p| p.into_inner());
                if let Some((_, bytes)) = held.as_mut() {
                    let n = bytes.len().min(buf.len());
                    buf[..n].copy_from_slice(&bytes[..n]);
                    bytes.drain(..n);
                    if bytes.is_empty() {
                        *held = None;
                    }
                    return Ok(n);
                }
                continue;
            }
            let n = self.device.read(buf).await?;
            let now = Instant::now();
            let due = {
                let mut injector = self.injector();
                if !injector.hears(now, n) {
                    continue;
                }
                injector.hand_over_at(now, n)
            };
            if due <= now {
                return Ok(n);
            }
            *self.held.lock().unwrap_or_else(|p| p.into_inner()) = Some((due, buf[..n].to_vec()));
        }
    }

    /// Writes `bytes` through the fault injector; what the line takes now goes out, the rest is dropped. Returns
    /// how many of the device's bytes were dropped for want of a reader (or a cable).
    pub fn write(&mut self, bytes: &[u8]) -> u64 {
        let out = self.injector().apply(bytes);
        let mut written = 0;
        if self.device.is_open() {
            while written < out.len() {
                match self.device.try_write(&out[written..]) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => written += n,
                }
            }
        }
        let dropped = (out.len() - written) as u64;
        let mut injector = self.injector();
        injector.stats.bytes_sent += written as u64;
        injector.stats.bytes_dropped += dropped;
        dropped
    }

    /// Waits for the next unplug or replug (for [`SerialLine::apply`]); pending for ever once every handle is
    /// gone.
    pub async fn next_control(&self) -> LineControl {
        let mut control = self.control.lock().await;
        if let Some(rx) = control.as_mut() {
            if let Some(c) = rx.recv().await {
                return LineControl(c);
            }
        }
        *control = None;
        drop(control);
        std::future::pending().await
    }

    /// Carries out an unplug or replug.
    pub fn apply(&mut self, control: LineControl) {
        match control.0 {
            PlugControl::Unplug(done) => {
                self.device.close();
                let _ = done.send(());
            }
            PlugControl::Replug(done) => {
                let _ = done.send(self.device.recreate());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bit_errors_come_at_the_set_rate() {
        let mut line = LineFaultInjector::new(5);
        line.set(|f| f.bit_error_rate = 1e-3);
        let frame = [0x55u8; 100];
        let mut flipped = 0u64;
        for _ in 0..1000 {
            let out = line.apply(&frame);
            assert_eq!(out.len(), frame.len());
            flipped += out
                .iter()
                .zip(frame)
                .map(|(a, b)| (a ^ b).count_ones() as u64)
                .sum::<u64>();
        }
        // 800,000 bits at 1e-3: 800 expected, sigma about 28.
        assert!((700..=900).contains(&flipped), "{flipped} bits flipped");
        assert_eq!(line.stats().bits_flipped, flipped);
        assert!(line.stats().writes_corrupted > 500 && line.stats().writes_corrupted <= flipped);
    }

    #[test]
    fn garbage_goes_before_the_write_and_is_counted() {
        let mut line = LineFaultInjector::new(6);
        line.set(|f| f.garbage_probability = 1.0);
        let out = line.apply(b"FRAME");
        assert!(out.ends_with(b"FRAME") && (6..=13).contains(&out.len()), "{out:?}");
        let s = line.stats();
        assert_eq!((s.garbage_bursts, s.garbage_bytes), (1, out.len() as u64 - 5));
    }

    #[test]
    fn a_cut_sends_half_a_write_then_nothing() {
        let mut line = LineFaultInjector::new(7);
        assert!(line.apply(b"").is_empty());
        line.set(|f| f.cut_next_write = true);
        assert_eq!(line.apply(b"").len(), 0, "an empty write is not the one cut");
        assert_eq!(line.apply(b"0123456789"), b"01234");
        assert!(line.apply(b"more").is_empty());
        assert!(line.faults().silent);
        let s = line.stats();
        assert_eq!((s.cuts, s.bytes_silenced, s.writes), (1, 9, 2));
        assert_eq!(line.apply(b"x").len(), 0);
        line.set(|f| f.silent = false);
        assert_eq!(line.apply(b"back"), b"back");
    }

    #[test]
    fn slow_input_is_handed_over_late_until_an_instant() {
        let mut inj = LineFaultInjector::new(1);
        let t0 = Instant::now();
        inj.set(|f| {
            f.slow_until = Some(t0 + Duration::from_secs(1));
            f.input_delay = Duration::from_millis(300);
        });
        assert_eq!(inj.hand_over_at(t0, 5), t0 + Duration::from_millis(300));
        let later = t0 + Duration::from_secs(2);
        assert_eq!(inj.hand_over_at(later, 7), later);
        assert_eq!(inj.stats().input_delayed, 5);
    }

    #[test]
    fn deaf_until_an_instant() {
        let mut line = LineFaultInjector::new(8);
        let now = Instant::now();
        line.set(|f| f.deaf_until = Some(now + std::time::Duration::from_secs(1)));
        assert!(!line.hears(now, 5));
        assert!(line.hears(now + std::time::Duration::from_secs(2), 5));
        assert_eq!(line.stats().input_ignored, 5);
    }
}
