//! Serving a [`GyroBoard`] on any byte stream: the one async loop shared by the pty device and in-process tests.

use crate::emu::gyro_board::GyroBoard;
use crate::emu::line::SharedLineFaults;
use locd_types::Truth;
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::time::Instant;

/// Runs `board` on `io` until the peer closes it (read returns 0) or an I/O error, returning that error. Everything
/// the board writes goes through `line` (garbage, bit errors, silence), and what the host writes is ignored while
/// `line` is deaf.
///
/// World time is seconds since `epoch` on tokio's clock (so a test with paused time runs the board in simulated
/// time); `truth` gives the world's true state at a world time. The board sits behind a mutex so the caller can
/// change its faults and read its sensor while it runs; the lock is never held across an await.
pub async fn serve_gyro_board<S, F>(
    io: S,
    board: Arc<Mutex<GyroBoard>>,
    line: SharedLineFaults,
    epoch: Instant,
    mut truth: F,
) -> std::io::Result<()>
where
    S: AsyncRead + AsyncWrite + Unpin,
    F: FnMut(f64) -> Truth,
{
    let (mut rx, mut tx) = tokio::io::split(io);
    let mut buf = [0u8; 256];
    loop {
        let now = epoch.elapsed().as_secs_f64();
        let (out, next) = {
            let mut b = board.lock().unwrap_or_else(|e| e.into_inner());
            let out = b.poll(now, &truth(now));
            (out, b.next_event_time())
        };
        let out = line.lock().unwrap_or_else(|e| e.into_inner()).apply(&out);
        if !out.is_empty() {
            tx.write_all(&out).await?;
        }
        // Without anything scheduled the board only waits for commands; a second is as good as forever.
        let wake = epoch + std::time::Duration::from_secs_f64(next.unwrap_or(now + 1.0).max(now));
        tokio::select! {
            read = rx.read(&mut buf) => {
                let n = read?;
                if n == 0 {
                    return Ok(());
                }
                let heard = line.lock().unwrap_or_else(|e| e.into_inner()).hears(std::time::Instant::now(), n);
                if !heard {
                    continue;
                }
                let now = epoch.elapsed().as_secs_f64();
                board.lock().unwrap_or_else(|e| e.into_inner()).receive(now, &buf[..n]);
            }
            _ = tokio::time::sleep_until(wake) => {}
        }
    }
}
