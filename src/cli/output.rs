//! Standard output of the commands, and how a closed pipe ends them: `locd marks | head` stops quietly and
//! successfully once `head` has what it wants, as Unix tools do.
//!
//! Rust ignores SIGPIPE, so a write to a closed pipe fails with `BrokenPipe` (and `println!` panics on it). Every
//! command writes through [`stdout`], which marks that failure as [`OutputClosed`]; [`closed`] finds it in a command's
//! error, so [`super::exit`] can tell it from a broken pipe elsewhere (the daemon's socket), which is an error.

use std::io::{self, Write};

/// Standard output was closed by its reader.
#[derive(Debug, thiserror::Error)]
#[error("standard output closed")]
pub struct OutputClosed;

/// Standard output, whose closed pipe is an [`OutputClosed`] error.
pub fn stdout() -> Stdout {
    Stdout(io::stdout().lock())
}

/// Writes `text` to [`stdout`] and flushes it.
pub fn print(text: &str) -> io::Result<()> {
    let mut out = stdout();
    out.write_all(text.as_bytes())?;
    out.flush()
}

/// See [`stdout`].
pub struct Stdout(io::StdoutLock<'static>);

fn mark_closed(e: io::Error) -> io::Error {
    if e.kind() == io::ErrorKind::BrokenPipe {
        io::Error::new(io::ErrorKind::BrokenPipe, OutputClosed)
    } else {
        e
    }
}

impl Write for Stdout {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.write(buf).map_err(mark_closed)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.0.flush().map_err(mark_closed)
    }
}

/// Whether `error` arose from standard output being closed.
pub fn closed(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        cause.is::<OutputClosed>()
            || cause
                .downcast_ref::<io::Error>()
                .and_then(io::Error::get_ref)
                .is_some_and(|inner| inner.is::<OutputClosed>())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn only_standard_output_closing_counts() {
        let write = || -> anyhow::Result<()> { Err(mark_closed(io::ErrorKind::BrokenPipe.into())).context("writing") };
        assert!(closed(&write().unwrap_err()));
        let socket = anyhow::Error::from(io::Error::from(io::ErrorKind::BrokenPipe)).context("writing to the daemon");
        assert!(!closed(&socket));
        assert!(!closed(&anyhow::Error::from(mark_closed(
            io::ErrorKind::StorageFull.into()
        ))));
    }
}
