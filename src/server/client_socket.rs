//! A Unix-socket client's connection as the server reads and writes it: the reactor watches it for reading only.
//!
//! Why not tokio's `UnixStream`: it registers every socket for reading and writing, and a Unix socket signals "writable
//! again" each time its peer reads what was sent. A watching client reads every pose, so each pose cost the daemon a
//! second wake-up per client, for an event no task waits for (`perf trace`: an `epoll_wait` returning EPOLLOUT for
//! the client's socket some milliseconds after each pose's `sendto`). Here writes go straight to the socket; only a
//! write that finds the socket's buffer full (a client that does not keep up) registers a duplicate of the descriptor
//! for writability, for as long as that write waits.

use std::io::{self, Read, Write};
use std::net::Shutdown;
use std::os::unix::net::UnixStream;
use std::pin::Pin;
use std::task::{ready, Context, Poll};
use tokio::io::unix::AsyncFd;
use tokio::io::{AsyncRead, AsyncWrite, Interest, ReadBuf};

/// One client's Unix-socket connection, non-blocking.
#[derive(Debug)]
pub struct ClientSocket {
    /// Registered for readability only.
    read: AsyncFd<UnixStream>,
    /// A duplicate registered for writability while a write waits for room in the socket's buffer.
    blocked_write: Option<AsyncFd<UnixStream>>,
}

impl ClientSocket {
    /// Takes over an accepted connection (moving it off tokio's reactor, where it is watched for writing too).
    pub fn from_tokio(stream: tokio::net::UnixStream) -> io::Result<ClientSocket> {
        let stream = stream.into_std()?;
        stream.set_nonblocking(true)?;
        Ok(ClientSocket {
            read: register(stream, Interest::READABLE)?,
            blocked_write: None,
        })
    }

    fn socket(&self) -> &UnixStream {
        self.read.get_ref()
    }
}

fn register(stream: UnixStream, interest: Interest) -> io::Result<AsyncFd<UnixStream>> {
    // SAFETY: the stream moves into the AsyncFd, which alone owns and closes its descriptor, so the descriptor stays
    // open and the same for the AsyncFd's whole lifetime.
    Ok(unsafe { AsyncFd::register_with_interest(stream, interest) }?)
}

impl AsyncRead for ClientSocket {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        crate::draining_read::poll_read_draining(&self.read, cx, buf, |mut s, bytes| s.read(bytes))
    }
}

impl ClientSocket {
    /// One `send` (a plain or a vectored write): straight to the socket, or, once the socket was full, when the
    /// reactor says there is room again.
    fn poll_send(
        &mut self,
        cx: &mut Context<'_>,
        mut send: impl FnMut(&UnixStream) -> io::Result<usize>,
    ) -> Poll<io::Result<usize>> {
        loop {
            if let Some(blocked) = &self.blocked_write {
                let mut guard = ready!(blocked.poll_write_ready(cx))?;
                match guard.try_io(|s| send(s.get_ref())) {
                    Ok(result) => {
                        // Room again (or the connection failed): stop watching for it.
                        drop(guard);
                        self.blocked_write = None;
                        return Poll::Ready(result);
                    }
                    Err(_would_block) => continue,
                }
            }
            match send(self.socket()) {
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    let duplicate = self.socket().try_clone()?;
                    self.blocked_write = Some(register(duplicate, Interest::WRITABLE)?);
                }
                result => return Poll::Ready(result),
            }
        }
    }
}

impl AsyncWrite for ClientSocket {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        self.poll_send(cx, |mut s| s.write(buf))
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        self.poll_send(cx, |mut s| s.write_vectored(bufs))
    }

    fn is_write_vectored(&self) -> bool {
        true
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(match self.socket().shutdown(Shutdown::Write) {
            Err(e) if e.kind() == io::ErrorKind::NotConnected => Ok(()),
            result => result,
        })
    }
}

#[cfg(test)]
mod tests;
