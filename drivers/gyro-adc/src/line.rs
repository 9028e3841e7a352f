//! Splitting a pure-ASCII byte stream (the board's command input) into bounded CR LF lines.
//!
//! The host side does not use this: there, lines are interleaved with binary frames and [`crate::Decoder`] separates
//! them. The board side sees only commands, so a plain line splitter with a length bound is all it needs.

/// What a [`LineReader`] produced.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Line {
    /// A complete line, terminator removed; invalid UTF-8 replaced, so it can still be answered with `ERR`.
    Text(String),
    /// A line longer than the bound; its bytes up to the next LF were discarded.
    Overlong,
}

/// Accumulates bytes and hands out complete lines; never holds more than its bound.
#[derive(Clone, Debug)]
pub struct LineReader {
    buf: Vec<u8>,
    max_len: usize,
    discarding: bool,
}

impl LineReader {
    /// A reader that refuses lines longer than `max_len` bytes (terminator excluded).
    pub fn new(max_len: usize) -> Self {
        LineReader {
            buf: Vec::new(),
            max_len,
            discarding: false,
        }
    }

    /// Feeds bytes; complete lines are appended to `out`. A bare LF ends a line as CR LF does.
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<Line>) {
        for &b in bytes {
            if b == b'\n' {
                if self.discarding {
                    self.discarding = false;
                } else {
                    if self.buf.last() == Some(&b'\r') {
                        self.buf.pop();
                    }
                    out.push(Line::Text(String::from_utf8_lossy(&self.buf).into_owned()));
                }
                self.buf.clear();
            } else if !self.discarding {
                self.buf.push(b);
                // One byte of slack for the CR of the terminator.
                if self.buf.len() > self.max_len + 1 {
                    self.buf.clear();
                    self.discarding = true;
                    out.push(Line::Overlong);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_and_bounds() {
        let mut r = LineReader::new(8);
        let mut out = Vec::new();
        r.push(b"ID?\r\nRA", &mut out);
        r.push(b"TE 100\r\n", &mut out);
        r.push(b"0123456789ABCDEF", &mut out);
        r.push(b"GHI\r\nSTOP\n", &mut out);
        assert_eq!(
            out,
            vec![
                Line::Text("ID?".into()),
                Line::Text("RATE 100".into()),
                Line::Overlong,
                Line::Text("STOP".into())
            ]
        );
    }
}
