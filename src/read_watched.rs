//! A non-blocking descriptor on tokio's reactor, watched for reading only and written straight.
//!
//! tokio's own types register a descriptor for reading and writing, and both a Unix socket and a tty report
//! "writable" although no task waits to write: a socket each time its peer reads what was sent, a pseudo-terminal
//! after every read of its input (`strace` of the daemon: an `epoll_wait` returning EPOLLOUT for the port or the
//! client right after each read or pose). Each such event is a turn of the reactor, or a wake-up of a daemon that
//! was already asleep. Here only a write that finds no room (a client that does not keep up, a serial line whose
//! output queue is full) registers a duplicate of the descriptor for writability, for as long as that write waits.

use std::io;
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::task::{ready, Context, Poll};
use tokio::io::unix::AsyncFd;
use tokio::io::{Interest, ReadBuf};

/// A descriptor set non-blocking by its owner, on the reactor for readability.
#[derive(Debug)]
pub struct ReadWatched<T: AsRawFd> {
    /// Registered for readability only.
    read: AsyncFd<T>,
    /// A duplicate registered for writability while a write waits for room.
    blocked_write: Option<AsyncFd<T>>,
}

fn register<T: AsRawFd>(io: T, interest: Interest) -> io::Result<AsyncFd<T>> {
    // SAFETY: `io` moves into the AsyncFd, which alone owns and closes its descriptor, so the descriptor stays open
    // and the same for the AsyncFd's whole lifetime.
    Ok(unsafe { AsyncFd::register_with_interest(io, interest) }?)
}

impl<T: AsRawFd + AsFd + From<OwnedFd>> ReadWatched<T> {
    /// Registers `io`, which must already be non-blocking, with the reactor of the current runtime.
    pub fn new(io: T) -> io::Result<ReadWatched<T>> {
        Ok(ReadWatched {
            read: register(io, Interest::READABLE)?,
            blocked_write: None,
        })
    }

    pub fn get_ref(&self) -> &T {
        self.read.get_ref()
    }

    /// The registration the reads wait on.
    pub fn readable(&self) -> &AsyncFd<T> {
        &self.read
    }

    /// Whether a write is waiting for room.
    pub fn waits_for_room(&self) -> bool {
        self.blocked_write.is_some()
    }

    /// One read with `read` once the descriptor is readable (`draining_read`).
    pub fn poll_read(
        &self,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
        read: impl FnMut(&T, &mut [u8]) -> io::Result<usize>,
    ) -> Poll<io::Result<()>> {
        crate::draining_read::poll_read_draining(&self.read, cx, buf, read)
    }

    /// One write (plain or vectored) with `send`: straight to the descriptor, or, once it had no room, when the
    /// reactor says there is room again.
    pub fn poll_send(
        &mut self,
        cx: &mut Context<'_>,
        mut send: impl FnMut(&T) -> io::Result<usize>,
    ) -> Poll<io::Result<usize>> {
        loop {
            if let Some(blocked) = &self.blocked_write {
                let mut guard = ready!(blocked.poll_write_ready(cx))?;
                match guard.try_io(|io| send(io.get_ref())) {
                    Ok(result) => {
                        // Room again (or the descriptor failed): stop watching for it.
                        drop(guard);
                        self.blocked_write = None;
                        return Poll::Ready(result);
                    }
                    Err(_would_block) => continue,
                }
            }
            match send(self.get_ref()) {
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    let duplicate = T::from(self.get_ref().as_fd().try_clone_to_owned()?);
                    self.blocked_write = Some(register(duplicate, Interest::WRITABLE)?);
                }
                result => return Poll::Ready(result),
            }
        }
    }
}
