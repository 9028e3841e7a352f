//! A pseudo-terminal standing in for a serial device: the emulator holds the master, the client under test opens
//! the slave through a stable symlink (`DIR/<name>`), as it would open `/dev/ttyUSB0`.
//!
//! The rules this follows were measured on Linux (see the project's serial notes, section 4):
//! - the master is opened `O_NOCTTY | O_CLOEXEC`, so a spawned daemon never inherits it (a leaked master would keep
//!   the slave alive and make "unplug" tests pass silently);
//! - the slave is set raw before a single byte is written, otherwise the line discipline turns CR into NL and echoes
//!   the emulator's own output back into its parser;
//! - the emulator keeps its own slave fd open for the pty's lifetime, so the master never sees EIO/HUP (a hot loop
//!   under epoll) when the client closes and reopens the port;
//! - the client gets a symlink, because a re-created pty gets a new `/dev/pts/N`.

use std::io;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{ready, Context, Poll};
use std::time::Instant;

use rustix::fs::{Mode, OFlags};
use rustix::pty::OpenptFlags;
use rustix::termios::{OptionalActions, QueueSelector};
use tokio::io::unix::AsyncFd;
use tokio::io::{AsyncRead, AsyncWrite, Interest, ReadBuf};

/// One open master/slave pair.
struct PtyPair {
    master: AsyncFd<OwnedFd>,
    /// The emulator's own slave fd: never read, only kept open (and used for termios and flushes).
    slave: OwnedFd,
    pts_path: PathBuf,
}

impl PtyPair {
    fn open() -> io::Result<PtyPair> {
        let master = rustix::pty::openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC)?;
        rustix::pty::grantpt(&master)?;
        rustix::pty::unlockpt(&master)?;
        let name = rustix::pty::ptsname(&master, Vec::new())?;
        let pts_path = PathBuf::from(name.to_string_lossy().into_owned());
        let slave = rustix::fs::open(
            &pts_path,
            OFlags::RDWR | OFlags::NOCTTY | OFlags::CLOEXEC | OFlags::NONBLOCK,
            Mode::empty(),
        )?;
        let mut termios = rustix::termios::tcgetattr(&slave)?;
        termios.make_raw();
        rustix::termios::tcsetattr(&slave, OptionalActions::Now, &termios)?;
        let flags = rustix::fs::fcntl_getfl(&master)?;
        rustix::fs::fcntl_setfl(&master, flags | OFlags::NONBLOCK)?;
        // SAFETY: the OwnedFd is moved into the AsyncFd, which alone owns and closes it, so the descriptor stays
        // open and the same for the AsyncFd's whole lifetime.
        let master = unsafe { AsyncFd::register_with_interest(master, Interest::READABLE | Interest::WRITABLE) }?;
        Ok(PtyPair {
            master,
            slave,
            pts_path,
        })
    }
}

/// An emulated serial device on a pseudo-terminal, reachable at a symlink.
///
/// Must be created inside a tokio runtime (the master is registered with the reactor).
pub struct PtyDevice {
    link: PathBuf,
    pair: Option<PtyPair>,
    write_log: Option<Arc<WriteLog>>,
}

/// Every chunk an emulator handed to the line, with the monotonic instant its `write` returned. Benchmarks decode
/// the chunks in order: a frame whose last byte is in a chunk left the device at that chunk's instant, which is the
/// start of the latency a client sees.
#[derive(Debug, Default)]
pub struct WriteLog {
    writes: Mutex<Vec<(Instant, Vec<u8>)>>,
}

impl WriteLog {
    fn record(&self, bytes: &[u8]) {
        let at = Instant::now();
        self.writes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push((at, bytes.to_vec()));
    }

    /// Takes the chunks recorded so far, oldest first.
    pub fn take(&self) -> Vec<(Instant, Vec<u8>)> {
        std::mem::take(&mut *self.writes.lock().unwrap_or_else(|p| p.into_inner()))
    }
}

impl PtyDevice {
    /// Creates a pty and the symlink `dir/name` pointing at its slave. An existing file or link at that path is
    /// replaced.
    pub fn create(dir: &Path, name: &str) -> io::Result<PtyDevice> {
        let mut device = PtyDevice {
            link: dir.join(name),
            pair: None,
            write_log: None,
        };
        device.recreate()?;
        Ok(device)
    }

    /// Records every write from now on in `log` (bytes accepted by the pty and when).
    pub fn log_writes(&mut self, log: Arc<WriteLog>) {
        self.write_log = Some(log);
    }

    fn logged(&self, bytes: &[u8]) {
        if let (Some(log), false) = (&self.write_log, bytes.is_empty()) {
            log.record(bytes);
        }
    }

    /// The symlink a client opens.
    pub fn link_path(&self) -> &Path {
        &self.link
    }

    /// The current `/dev/pts/N` behind the link, or `None` while unplugged.
    pub fn pts_path(&self) -> Option<&Path> {
        self.pair.as_ref().map(|p| p.pts_path.as_path())
    }

    /// Whether the device is plugged in.
    pub fn is_open(&self) -> bool {
        self.pair.is_some()
    }

    /// Unplugs the device: closes master and slave (the client's reads then return 0 bytes, its writes fail with
    /// EIO, and the pts node disappears) and removes the symlink, as a USB serial adapter's node disappears.
    pub fn close(&mut self) {
        self.pair = None;
        let _ = std::fs::remove_file(&self.link);
    }

    /// Replugs the device: closes any current pair, opens a new one (a new pts number) and atomically points the
    /// symlink at it.
    pub fn recreate(&mut self) -> io::Result<()> {
        self.pair = None;
        let pair = PtyPair::open()?;
        let tmp = self.link.with_file_name(format!(
            ".{}.{}.tmp",
            self.link.file_name().map(|n| n.to_string_lossy()).unwrap_or_default(),
            std::process::id()
        ));
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&pair.pts_path, &tmp)?;
        std::fs::rename(&tmp, &self.link)?;
        self.pair = Some(pair);
        Ok(())
    }

    fn pair(&self) -> io::Result<&PtyPair> {
        self.pair
            .as_ref()
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotConnected, "pty device is unplugged"))
    }

    /// Reads what the client wrote. Waits until at least one byte is available; never returns 0 while open, since
    /// the emulator's own slave fd keeps the line up.
    pub async fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        let pair = self.pair()?;
        loop {
            let mut guard = pair.master.readable().await?;
            match guard.try_io(|fd| rustix::io::read(fd.get_ref().as_fd(), &mut *buf).map_err(io::Error::from)) {
                Ok(result) => return result,
                Err(_would_block) => continue,
            }
        }
    }

    /// Writes all of `data` to the client, waiting while the pty's buffer (about 18 KiB) is full.
    pub async fn write_all(&self, mut data: &[u8]) -> io::Result<()> {
        let pair = self.pair()?;
        while !data.is_empty() {
            let mut guard = pair.master.writable().await?;
            match guard.try_io(|fd| rustix::io::write(fd.get_ref().as_fd(), data).map_err(io::Error::from)) {
                Ok(Ok(n)) => {
                    self.logged(&data[..n]);
                    data = &data[n..];
                }
                Ok(Err(e)) => return Err(e),
                Err(_would_block) => continue,
            }
        }
        Ok(())
    }

    /// Writes what fits without waiting and returns how many bytes were accepted. A real serial line drops what
    /// nobody reads; an emulator streaming to an absent client uses this (with [`PtyDevice::discard_unread`]) so it
    /// never stalls.
    pub fn try_write(&self, data: &[u8]) -> io::Result<usize> {
        let pair = self.pair()?;
        match rustix::io::write(pair.master.get_ref().as_fd(), data) {
            Ok(n) => {
                self.logged(&data[..n]);
                Ok(n)
            }
            Err(rustix::io::Errno::AGAIN) => Ok(0),
            Err(e) => Err(e.into()),
        }
    }

    /// Drops bytes the emulator wrote that no client has read yet (the slave's input queue), as a serial line
    /// would have lost them while nothing was listening.
    pub fn discard_unread(&self) -> io::Result<()> {
        let pair = self.pair()?;
        rustix::termios::tcflush(&pair.slave, QueueSelector::IFlush)?;
        Ok(())
    }

    /// The slave's current termios, as the client last set it (termios is shared by every fd of the slave), for
    /// tests that check the client's port configuration.
    pub fn slave_termios(&self) -> io::Result<rustix::termios::Termios> {
        let pair = self.pair()?;
        Ok(rustix::termios::tcgetattr(&pair.slave)?)
    }
}

impl PtyDevice {
    /// The master as a tokio byte stream, for emulators written against `AsyncRead + AsyncWrite`. It fails with
    /// `NotConnected` while the device is unplugged.
    pub fn stream(&self) -> PtyStream<'_> {
        PtyStream { device: self }
    }
}

/// [`PtyDevice`]'s master as `AsyncRead + AsyncWrite` (borrowed; the device stays the owner).
pub struct PtyStream<'a> {
    device: &'a PtyDevice,
}

impl AsyncRead for PtyStream<'_> {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let pair = self.device.pair()?;
        loop {
            let mut guard = ready!(pair.master.poll_read_ready(cx))?;
            let unfilled = buf.initialize_unfilled();
            match guard.try_io(|fd| rustix::io::read(fd.get_ref().as_fd(), &mut *unfilled).map_err(io::Error::from)) {
                Ok(Ok(n)) => {
                    buf.advance(n);
                    return Poll::Ready(Ok(()));
                }
                Ok(Err(e)) => return Poll::Ready(Err(e)),
                Err(_would_block) => continue,
            }
        }
    }
}

impl AsyncWrite for PtyStream<'_> {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, data: &[u8]) -> Poll<io::Result<usize>> {
        let pair = self.device.pair()?;
        loop {
            let mut guard = ready!(pair.master.poll_write_ready(cx))?;
            match guard.try_io(|fd| rustix::io::write(fd.get_ref().as_fd(), data).map_err(io::Error::from)) {
                Ok(Ok(n)) => {
                    self.device.logged(&data[..n]);
                    return Poll::Ready(Ok(n));
                }
                Ok(Err(e)) => return Poll::Ready(Err(e)),
                Err(_would_block) => continue,
            }
        }
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}

impl Drop for PtyDevice {
    fn drop(&mut self) {
        self.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};
    use std::os::unix::fs::OpenOptionsExt;
    use std::time::Duration;

    fn open_client(path: &Path) -> std::fs::File {
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(rustix::fs::OFlags::NOCTTY.bits() as i32)
            .open(path)
            .expect("open slave through the link")
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hil-pty-{}-{}", tag, std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[tokio::test]
    async fn bytes_pass_both_ways_unmangled() {
        let dir = temp_dir("both");
        let dev = PtyDevice::create(&dir, "dev").unwrap();
        let mut client = open_client(dev.link_path());
        // Every byte value, CR and NL included, must arrive as written (raw mode before the first write).
        let all: Vec<u8> = (0..=255u8).collect();
        dev.write_all(&all).await.unwrap();
        let mut got = vec![0u8; 256];
        let reader = tokio::task::spawn_blocking(move || {
            client.read_exact(&mut got).unwrap();
            client.write_all(b"AB\r\n\x00\xff").unwrap();
            got
        });
        let got = tokio::time::timeout(Duration::from_secs(10), reader)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(got, all);
        let mut buf = Vec::new();
        let mut chunk = [0u8; 64];
        while buf.len() < 6 {
            let n = tokio::time::timeout(Duration::from_secs(10), dev.read(&mut chunk))
                .await
                .unwrap()
                .unwrap();
            buf.extend_from_slice(&chunk[..n]);
        }
        assert_eq!(buf, b"AB\r\n\x00\xff");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[tokio::test]
    async fn unplug_and_replug_gives_a_new_pts_behind_the_same_link() {
        let dir = temp_dir("replug");
        let mut dev = PtyDevice::create(&dir, "dev").unwrap();
        let first = dev.pts_path().unwrap().to_path_buf();
        assert_eq!(std::fs::read_link(dev.link_path()).unwrap(), first);
        let mut client = open_client(dev.link_path());

        dev.close();
        assert!(!dev.is_open());
        assert!(
            std::fs::symlink_metadata(dev.link_path()).is_err(),
            "link removed on unplug"
        );
        // The client sees end of file, as a daemon does when a USB adapter is pulled.
        let mut buf = [0u8; 8];
        assert_eq!(client.read(&mut buf).unwrap(), 0);
        assert!(client.write_all(b"x").is_err());
        assert!(
            dev.read(&mut buf).await.is_err(),
            "reading an unplugged device is an error"
        );

        dev.recreate().unwrap();
        let second = dev.pts_path().unwrap().to_path_buf();
        assert_eq!(std::fs::read_link(dev.link_path()).unwrap(), second);
        let mut client = open_client(dev.link_path());
        dev.write_all(b"hello").await.unwrap();
        let got = tokio::task::spawn_blocking(move || {
            let mut b = [0u8; 5];
            client.read_exact(&mut b).unwrap();
            b
        })
        .await
        .unwrap();
        assert_eq!(&got, b"hello");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[tokio::test]
    async fn stream_reads_and_writes_through_tokio_io() {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let dir = temp_dir("stream");
        let dev = PtyDevice::create(&dir, "dev").unwrap();
        let mut client = open_client(dev.link_path());
        let mut stream = dev.stream();
        stream.write_all(b"ping\r").await.unwrap();
        let echo = tokio::task::spawn_blocking(move || {
            let mut b = [0u8; 5];
            client.read_exact(&mut b).unwrap();
            client.write_all(b"pong").unwrap();
            b
        })
        .await
        .unwrap();
        assert_eq!(&echo, b"ping\r");
        let mut got = [0u8; 4];
        tokio::time::timeout(Duration::from_secs(5), stream.read_exact(&mut got))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(&got, b"pong");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[tokio::test]
    async fn client_close_does_not_hang_up_the_master() {
        let dir = temp_dir("reopen");
        let dev = PtyDevice::create(&dir, "dev").unwrap();
        {
            let mut c = open_client(dev.link_path());
            c.write_all(b"1").unwrap();
        }
        let mut buf = [0u8; 4];
        let n = tokio::time::timeout(Duration::from_secs(5), dev.read(&mut buf))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(&buf[..n], b"1");
        // With the client gone the master must not report EIO: data written now waits for the next client.
        dev.write_all(b"later").await.unwrap();
        let mut c = open_client(dev.link_path());
        let got = tokio::task::spawn_blocking(move || {
            let mut b = [0u8; 5];
            c.read_exact(&mut b).unwrap();
            b
        })
        .await
        .unwrap();
        assert_eq!(&got, b"later");
        dev.write_all(b"stale").await.unwrap();
        dev.discard_unread().unwrap();
        assert!(dev.try_write(b"z").unwrap() == 1);
        std::fs::remove_dir_all(&dir).ok();
    }
}
