//! A Unix-socket client's connection as the server reads and writes it: the reactor watches it for reading only.
//!
//! Why not tokio's `UnixStream`: it registers every socket for reading and writing, and a Unix socket signals "writable
//! again" each time its peer reads what was sent. A watching client reads every pose, so each pose cost the daemon a
//! second wake-up per client, for an event no task waits for (`perf trace`: an `epoll_wait` returning EPOLLOUT for
//! the client's socket some milliseconds after each pose's `sendto`). `ReadWatched` writes straight to the socket and
//! watches it for writability only while a write finds its buffer full (a client that does not keep up).

use crate::read_watched::ReadWatched;
use std::io::{self, Read, Write};
use std::net::Shutdown;
use std::os::unix::net::UnixStream;
use std::pin::Pin;
use std::task::{Context, Poll};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// One client's Unix-socket connection, non-blocking.
#[derive(Debug)]
pub struct ClientSocket {
    io: ReadWatched<UnixStream>,
}

impl ClientSocket {
    /// Takes over an accepted connection (moving it off tokio's reactor, where it is watched for writing too).
    pub fn from_tokio(stream: tokio::net::UnixStream) -> io::Result<ClientSocket> {
        let stream = stream.into_std()?;
        stream.set_nonblocking(true)?;
        Ok(ClientSocket {
            io: ReadWatched::new(stream)?,
        })
    }

    fn socket(&self) -> &UnixStream {
        self.io.get_ref()
    }
}

impl AsyncRead for ClientSocket {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        self.io.poll_read(cx, buf, |mut s, bytes| s.read(bytes))
    }
}

impl AsyncWrite for ClientSocket {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        self.io.poll_send(cx, |mut s| s.write(buf))
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        self.io.poll_send(cx, |mut s| s.write_vectored(bufs))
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
