//! Any bytes, in any chunking, through the server's bounded line reader, checked against a plain model of it: every
//! LF-terminated line shorter than the limit comes out whole, every longer one is reported once as too long, and an
//! unterminated tail is dropped at the end, after being reported as too long if it is over the limit.
#![no_main]

use libfuzzer_sys::fuzz_target;
use locd::server::line_reader::{Incoming, LineReader};
use std::pin::Pin;
use std::task::{Context, Poll};
use tokio::io::{AsyncRead, ReadBuf};

/// Hands out its bytes at most `chunk` at a time.
struct Chunked<'a> {
    data: &'a [u8],
    chunk: usize,
}

impl AsyncRead for Chunked<'_> {
    fn poll_read(mut self: Pin<&mut Self>, _: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<std::io::Result<()>> {
        let n = self.chunk.min(self.data.len()).min(buf.remaining());
        buf.put_slice(&self.data[..n]);
        self.data = &self.data[n..];
        Poll::Ready(Ok(()))
    }
}

/// What the reader must produce, skipped-chunk reports left out.
#[derive(Debug, PartialEq)]
enum Expected {
    Line(Vec<u8>),
    TooLong,
}

fn model(data: &[u8], limit: usize) -> Vec<Expected> {
    let (lines, tail) = match data.iter().rposition(|&b| b == b'\n') {
        Some(last_lf) => (&data[..last_lf], &data[last_lf + 1..]),
        None => (&data[..0], data),
    };
    let mut expected: Vec<Expected> = if data.contains(&b'\n') {
        lines
            .split(|&b| b == b'\n')
            .map(|line| if line.len() < limit { Expected::Line(line.to_vec()) } else { Expected::TooLong })
            .collect()
    } else {
        Vec::new()
    };
    // An unterminated line is reported as soon as it is over the limit, before its end arrives.
    if tail.len() > limit {
        expected.push(Expected::TooLong);
    }
    expected
}

fuzz_target!(|data: &[u8]| {
    let Some((&[chunk, limit], data)) = data.split_first_chunk::<2>() else { return };
    let chunk = usize::from(chunk) % 97 + 1;
    let limit = usize::from(limit) % 200 + 1;
    let runtime = tokio::runtime::Builder::new_current_thread().build().expect("a runtime");
    let got = runtime.block_on(async {
        let mut reader = LineReader::new(Chunked { data, chunk }, limit);
        let mut got = Vec::new();
        // Each call consumes at least one byte or ends, so this is a bound, never reached.
        for _ in 0..=data.len() + 1 {
            match reader.next().await.expect("reads from memory do not fail") {
                Incoming::Line(line) => got.push(Expected::Line(line.to_vec())),
                Incoming::TooLong => got.push(Expected::TooLong),
                Incoming::Skipped => {}
                Incoming::Closed => return got,
            }
        }
        panic!("the reader did not reach the end of {} bytes", data.len());
    });
    assert_eq!(got, model(data, limit), "chunk {chunk}, limit {limit}");
});
