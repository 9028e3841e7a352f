//! One read of a non-blocking descriptor on tokio's reactor that gives up the readiness when it drained the input.
//!
//! tokio keeps a descriptor's readiness until a read fails with `EAGAIN`, so a task that reads whatever arrived and
//! waits again would pay one failing `read` per wake-up. A read that returns fewer bytes than asked for has emptied
//! the kernel's queue (a tty's input or a socket's receive queue), so the readiness can be cleared with it; tokio
//! clears it only if no new event arrived meanwhile, so bytes that come right after the read still wake the task. A
//! full buffer keeps the readiness and the next read takes the rest; a 0-byte read (hang-up, or the peer closed) keeps
//! it too, so the reader sees the end again.
//! Used by the serial ports (`devices::serial_port`) and the Unix-socket clients (`server::client_socket`).

use std::io;
use std::task::{ready, Context, Poll};
use tokio::io::unix::AsyncFd;
use tokio::io::ReadBuf;

/// Reads into `buf` with `read` once `fd` is readable, clearing its readiness after a short read.
pub fn poll_read_draining<T: std::os::fd::AsRawFd>(
    fd: &AsyncFd<T>,
    cx: &mut Context<'_>,
    buf: &mut ReadBuf<'_>,
    mut read: impl FnMut(&T, &mut [u8]) -> io::Result<usize>,
) -> Poll<io::Result<()>> {
    loop {
        let mut guard = ready!(fd.poll_read_ready(cx))?;
        let unfilled = buf.initialize_unfilled();
        let wanted = unfilled.len();
        match guard.try_io(|fd| read(fd.get_ref(), &mut *unfilled)) {
            Ok(Ok(n)) => {
                if n > 0 && n < wanted {
                    guard.clear_ready();
                }
                buf.advance(n);
                return Poll::Ready(Ok(()));
            }
            Ok(Err(e)) => return Poll::Ready(Err(e)),
            // EAGAIN: the readiness was stale; `try_io` cleared it, so wait again.
            Err(_would_block) => continue,
        }
    }
}
