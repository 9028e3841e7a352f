//! An open serial port as the device tasks read and write it: the tty's file descriptor, non-blocking, registered
//! with tokio's reactor once, read and written directly.
//!
//! Why not tokio-serial's `SerialStream`: its read keeps the descriptor's readiness after a read that drained the
//! line, so every wake-up cost a second `read` that returned `EAGAIN` before the task could wait again (one extra
//! syscall per read of the port, and on the latency path of the frame that follows). Reads here go through
//! `draining_read`, which clears the readiness when a short read emptied the tty's input queue. And a tty reports
//! "writable" after every read of its input, so the port is watched for writability only while a write waits for
//! room in its output queue (`read_watched`).
//!
//! The port is opened by serialport (`devices::port::open_serial`: O_NOCTTY, TIOCEXCL and flock, raw 8N1); this
//! type only owns the descriptor it hands over.

use std::io;
use std::os::fd::{AsFd, BorrowedFd, FromRawFd, IntoRawFd, OwnedFd};
use std::pin::Pin;
use std::task::{Context, Poll};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

use crate::read_watched::ReadWatched;

/// An open tty, non-blocking, on tokio's reactor.
#[derive(Debug)]
pub struct SerialPort {
    io: ReadWatched<OwnedFd>,
}

impl SerialPort {
    /// Takes over `fd` (a tty or any other pollable character device), sets it non-blocking and registers it with
    /// the reactor of the current runtime.
    pub fn from_fd(fd: OwnedFd) -> io::Result<SerialPort> {
        rustix::io::ioctl_fionbio(&fd, true)?;
        Ok(SerialPort {
            io: ReadWatched::new(fd)?,
        })
    }

    /// Takes over the descriptor of a port serialport opened (its `TTYPort`, which leaves it blocking).
    pub fn from_tty(tty: impl IntoRawFd) -> io::Result<SerialPort> {
        // SAFETY: `into_raw_fd` gives up the port's ownership of its open descriptor, which nothing else holds.
        let fd = unsafe { OwnedFd::from_raw_fd(tty.into_raw_fd()) };
        SerialPort::from_fd(fd)
    }
}

impl AsFd for SerialPort {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.io.get_ref().as_fd()
    }
}

impl AsyncRead for SerialPort {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        self.io.poll_read(cx, buf, |fd, bytes| {
            rustix::io::read(fd, bytes).map_err(io::Error::from)
        })
    }
}

impl AsyncWrite for SerialPort {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        self.io
            .poll_send(cx, |fd| rustix::io::write(fd, buf).map_err(io::Error::from))
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        // Writes go straight to the tty; draining the line (tcdrain) would block the thread.
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}

#[cfg(test)]
mod tests;
