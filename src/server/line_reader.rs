//! Request lines from a client, bounded: a line longer than the limit is reported once and then skipped up to its
//! end, so an oversized or newline-free request costs the server a fixed buffer and the connection survives.

use bytes::{Bytes, BytesMut};
use tokio::io::{AsyncRead, AsyncReadExt};

/// What the next read produced.
#[derive(Debug, PartialEq)]
pub enum Incoming {
    /// One line, without its LF.
    Line(Bytes),
    /// A line went over the limit; its bytes are being skipped.
    TooLong,
    /// Another `chunk` bytes of an oversized line were skipped (for flood accounting).
    Skipped,
    /// The client closed its side (any unterminated half line is dropped).
    Closed,
}

pub struct LineReader<R> {
    inner: R,
    buf: BytesMut,
    limit: usize,
    /// Inside an oversized line: drop bytes until the next LF.
    skipping: bool,
}

impl<R: AsyncRead + Unpin> LineReader<R> {
    /// `limit` is the longest line accepted, line ending included.
    pub fn new(inner: R, limit: usize) -> Self {
        LineReader {
            inner,
            buf: BytesMut::with_capacity(limit.min(4096)),
            limit,
            skipping: false,
        }
    }

    /// The next line. Cancel-safe: bytes already read stay in the buffer if the future is dropped.
    pub async fn next(&mut self) -> std::io::Result<Incoming> {
        loop {
            if let Some(incoming) = self.take_buffered() {
                return Ok(incoming);
            }
            if self.buf.capacity() - self.buf.len() < 512 {
                self.buf.reserve(1024);
            }
            if self.inner.read_buf(&mut self.buf).await? == 0 {
                return Ok(Incoming::Closed);
            }
        }
    }

    fn take_buffered(&mut self) -> Option<Incoming> {
        let newline = self.buf.iter().position(|&b| b == b'\n');
        if self.skipping {
            return match newline {
                Some(i) => {
                    let _ = self.buf.split_to(i + 1);
                    self.skipping = false;
                    self.take_buffered()
                }
                None if self.buf.len() >= self.limit => {
                    self.buf.clear();
                    Some(Incoming::Skipped)
                }
                None => {
                    self.buf.clear();
                    None
                }
            };
        }
        match newline {
            Some(i) if i < self.limit => {
                let line = self.buf.split_to(i + 1).freeze();
                Some(Incoming::Line(line.slice(..i)))
            }
            Some(i) => {
                let _ = self.buf.split_to(i + 1);
                Some(Incoming::TooLong)
            }
            None if self.buf.len() > self.limit => {
                self.buf.clear();
                self.skipping = true;
                Some(Incoming::TooLong)
            }
            None => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn all(input: Vec<u8>, limit: usize) -> Vec<Incoming> {
        let mut r = LineReader::new(&input[..], limit);
        let mut out = vec![];
        loop {
            let x = r.next().await.unwrap();
            let done = x == Incoming::Closed;
            out.push(x);
            if done {
                return out;
            }
        }
    }

    #[tokio::test]
    async fn lines_oversize_and_half_lines() {
        let mut input = b"?POSE;\r\n?STATUS;\n".to_vec();
        input.extend(std::iter::repeat_n(b'x', 50));
        input.extend(b"\n?MARKS;\n?HALF");
        let got = all(input, 16).await;
        assert_eq!(
            got,
            vec![
                Incoming::Line(Bytes::from_static(b"?POSE;\r")),
                Incoming::Line(Bytes::from_static(b"?STATUS;")),
                Incoming::TooLong,
                Incoming::Line(Bytes::from_static(b"?MARKS;")),
                Incoming::Closed,
            ]
        );
    }

    #[tokio::test]
    async fn endless_line_is_skipped_in_bounded_chunks() {
        let mut input = vec![b'y'; 10_000];
        input.extend(b"\n?POSE;\n");
        let got = all(input, 1000).await;
        assert_eq!(got[0], Incoming::TooLong);
        let skipped = got.iter().filter(|x| **x == Incoming::Skipped).count();
        assert!((1..=10).contains(&skipped), "{skipped}");
        assert_eq!(got[got.len() - 2], Incoming::Line(Bytes::from_static(b"?POSE;")));
    }
}
