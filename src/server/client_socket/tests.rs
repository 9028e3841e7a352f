//! The connection over a real socket pair: the test holds the client's end.

use super::*;
use bytes::Buf;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

fn pair() -> (ClientSocket, std::os::unix::net::UnixStream) {
    let (server, client) = tokio::net::UnixStream::pair().unwrap();
    let client = client.into_std().unwrap();
    client.set_nonblocking(false).unwrap();
    (ClientSocket::from_tokio(server).unwrap(), client)
}

#[tokio::test]
async fn requests_are_read_and_replies_written() {
    let (mut server, mut client) = pair();
    client.write_all(b"?POSE;\n").unwrap();
    let mut buf = [0u8; 64];
    let n = tokio::time::timeout(Duration::from_secs(2), server.read(&mut buf))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(&buf[..n], b"?POSE;\n");
    server.write_all(b"{\"class\":\"POSE\"}\n").await.unwrap();
    let mut got = [0u8; 17];
    client.read_exact(&mut got).unwrap();
    assert_eq!(&got, b"{\"class\":\"POSE\"}\n");
}

#[tokio::test]
async fn a_write_waits_for_room_while_the_client_lags_then_completes() {
    let (mut server, mut client) = pair();
    // Far more than a socket's buffer holds: the writes block until the client reads.
    let line = vec![b'x'; 4096];
    let total = 4 << 20;
    let reader = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(100));
        let mut got = 0usize;
        let mut buf = vec![0u8; 65536];
        while got < total {
            let n = client.read(&mut buf).unwrap();
            assert!(buf[..n].iter().all(|b| *b == b'x'));
            got += n;
        }
        got
    });
    let written = async {
        for _ in 0..total / line.len() {
            server.write_all(&line).await.unwrap();
        }
    };
    tokio::time::timeout(Duration::from_secs(10), written)
        .await
        .expect("the writes never completed");
    assert!(
        !server.io.waits_for_room(),
        "a write that completed still watches for room"
    );
    assert_eq!(reader.join().unwrap(), total);
}

#[tokio::test]
async fn a_write_to_a_client_that_left_fails_and_its_close_reads_as_end() {
    let (mut server, client) = pair();
    drop(client);
    let mut buf = [0u8; 8];
    let n = tokio::time::timeout(Duration::from_secs(2), server.read(&mut buf))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(n, 0);
    let e = server
        .write_all(b"late\n")
        .await
        .expect_err("a write to a closed connection");
    assert_eq!(e.kind(), io::ErrorKind::BrokenPipe, "{e}");
}

#[tokio::test]
async fn lines_written_together_arrive_in_order() {
    let (mut server, mut client) = pair();
    assert!(server.is_write_vectored());
    let mut lines =
        bytes::Bytes::from_static(b"{\"class\":\"POSE\"}\n").chain(bytes::Bytes::from_static(b"{\"class\":\"TPV\"}\n"));
    server.write_all_buf(&mut lines).await.unwrap();
    let mut got = [0u8; 33];
    client.read_exact(&mut got).unwrap();
    assert_eq!(&got, b"{\"class\":\"POSE\"}\n{\"class\":\"TPV\"}\n");
}
