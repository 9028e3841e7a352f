//! The port over a pseudo-terminal: the device's end is the master, the daemon's the slave opened by path.

use super::*;
use crate::devices::port::open_serial;
use rustix::fs::{Mode, OFlags};
use rustix::pty::OpenptFlags;
use std::path::PathBuf;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// A pty master (blocking, the test's device end) and its slave's path, set raw before the daemon's end opens it.
struct Pty {
    master: OwnedFd,
    /// Kept open so the line does not hang up between opens of the slave.
    _slave: OwnedFd,
    path: PathBuf,
}

impl Pty {
    fn new() -> Pty {
        let master = rustix::pty::openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC).unwrap();
        rustix::pty::grantpt(&master).unwrap();
        rustix::pty::unlockpt(&master).unwrap();
        let path = PathBuf::from(
            rustix::pty::ptsname(&master, Vec::new())
                .unwrap()
                .to_string_lossy()
                .into_owned(),
        );
        let slave = rustix::fs::open(&path, OFlags::RDWR | OFlags::NOCTTY | OFlags::CLOEXEC, Mode::empty()).unwrap();
        let mut termios = rustix::termios::tcgetattr(&slave).unwrap();
        termios.make_raw();
        rustix::termios::tcsetattr(&slave, rustix::termios::OptionalActions::Now, &termios).unwrap();
        Pty {
            master,
            _slave: slave,
            path,
        }
    }

    fn write(&self, bytes: &[u8]) {
        assert_eq!(rustix::io::write(&self.master, bytes).unwrap(), bytes.len());
    }
}

/// Whether the port's descriptor counts as readable without waiting for the reactor.
fn looks_readable(port: &SerialPort) -> bool {
    let mut cx = Context::from_waker(std::task::Waker::noop());
    match port.io.readable().poll_read_ready(&mut cx) {
        Poll::Ready(Ok(_guard)) => true,
        Poll::Ready(Err(e)) => panic!("{e}"),
        Poll::Pending => false,
    }
}

async fn read_within(port: &mut SerialPort, buf: &mut [u8]) -> usize {
    tokio::time::timeout(Duration::from_secs(2), port.read(buf))
        .await
        .expect("the read did not return within 2 s")
        .unwrap()
}

#[tokio::test]
async fn a_short_read_takes_everything_there_and_waits_for_the_next_event_without_another_read() {
    let pty = Pty::new();
    let mut port = open_serial(&pty.path, 115_200).unwrap();
    pty.write(b"$GPGGA,1*00\r\n$GPRMC,2*00\r\n");
    // Let the line discipline move the bytes to the input queue, so one read sees both sentences.
    tokio::time::sleep(Duration::from_millis(50)).await;
    let mut buf = [0u8; 4096];
    let n = read_within(&mut port, &mut buf).await;
    assert_eq!(&buf[..n], b"$GPGGA,1*00\r\n$GPRMC,2*00\r\n");
    // The queue is empty, and the port knows it without a read that fails with EAGAIN.
    assert!(
        !looks_readable(&port),
        "readiness kept after a read that drained the port"
    );
    // Bytes that come next still wake the reader.
    pty.write(b"$GPGST,3*00\r\n");
    let n = read_within(&mut port, &mut buf).await;
    assert_eq!(&buf[..n], b"$GPGST,3*00\r\n");
}

#[tokio::test]
async fn a_full_buffer_keeps_the_readiness_and_the_next_read_takes_the_rest() {
    let pty = Pty::new();
    let mut port = open_serial(&pty.path, 115_200).unwrap();
    let bytes: Vec<u8> = (0..200u8).collect();
    pty.write(&bytes);
    tokio::time::sleep(Duration::from_millis(50)).await;
    let mut buf = [0u8; 64];
    let mut got = Vec::new();
    while got.len() < bytes.len() {
        let n = read_within(&mut port, &mut buf).await;
        assert!(n > 0);
        got.extend_from_slice(&buf[..n]);
        if got.len() < bytes.len() && n == buf.len() {
            assert!(looks_readable(&port), "a full read must not clear the readiness");
        }
    }
    assert_eq!(got, bytes);
}

#[tokio::test]
async fn writes_reach_the_device() {
    let pty = Pty::new();
    let mut port = open_serial(&pty.path, 9_600).unwrap();
    port.write_all(b"LOG COM1 BESTPOSB ONTIME 0.1\r\n").await.unwrap();
    port.flush().await.unwrap();
    let mut buf = [0u8; 64];
    let n = rustix::io::read(&pty.master, &mut buf[..]).unwrap();
    assert_eq!(&buf[..n], b"LOG COM1 BESTPOSB ONTIME 0.1\r\n");
}

#[tokio::test]
async fn the_device_end_closing_ends_the_read_at_once() {
    let pty = Pty::new();
    let mut port = open_serial(&pty.path, 115_200).unwrap();
    pty.write(b"abc");
    let mut buf = [0u8; 16];
    assert_eq!(read_within(&mut port, &mut buf).await, 3);
    drop(pty);
    // The slave of a closed master reads 0 bytes (or fails): either way at once, never a hang.
    let read = tokio::time::timeout(Duration::from_secs(2), port.read(&mut buf)).await;
    match read.expect("the read hung after the device end closed") {
        Ok(n) => assert_eq!(n, 0),
        Err(e) => assert_eq!(e.raw_os_error(), Some(5), "{e}"),
    }
}

#[tokio::test]
async fn the_port_is_exclusive_and_free_again_once_dropped() {
    let pty = Pty::new();
    let port = open_serial(&pty.path, 115_200).unwrap();
    let again = open_serial(&pty.path, 115_200).expect_err("a second open of a port in use");
    assert!(!again.is_missing(), "{again}");
    drop(port);
    open_serial(&pty.path, 115_200).expect("the port is free again");
}

#[test]
fn an_absent_port_is_missing() {
    let e = open_serial(std::path::Path::new("/dev/locd-test-no-such-port"), 115_200).unwrap_err();
    assert!(e.is_missing(), "{e}");
}

#[tokio::test]
async fn a_write_waits_for_room_while_the_device_lags_then_completes() {
    let pty = Pty::new();
    let mut port = open_serial(&pty.path, 115_200).unwrap();
    // Far more than a pty's queues hold: the writes block until the device end reads.
    let total = 1 << 20;
    let master = pty.master.try_clone().unwrap();
    let reader = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(100));
        let mut got = 0usize;
        let mut buf = vec![0u8; 65536];
        while got < total {
            let n = rustix::io::read(&master, &mut buf).unwrap();
            assert!(buf[..n].iter().all(|b| *b == b'x'));
            got += n;
        }
        got
    });
    let chunk = vec![b'x'; 4096];
    let written = async {
        for _ in 0..total / chunk.len() {
            port.write_all(&chunk).await.unwrap();
        }
    };
    tokio::time::timeout(Duration::from_secs(10), written)
        .await
        .expect("the writes never completed");
    assert!(
        !port.io.waits_for_room(),
        "a write that completed still watches for room"
    );
    assert_eq!(reader.join().unwrap(), total);
}
