//! The pose socket's protocol: gpsd-shaped JSON lines.
//!
//! The server speaks first with a VERSION object; a client sends requests `?NAME;` or `?NAME={json}` (one per line);
//! every reply is one JSON object with a `class`, terminated by CR LF. No reply ever contains `null`: an unknown value
//! is left out, and a float that is not finite counts as unknown. The full description is docs/protocol.md.
//!
//! This module is pure: request parsing and reply building, no sockets. The server (`crate::server`) does the I/O.

pub mod reply;
pub mod request;
pub mod snapshot;
pub mod tpv;

/// Bumped for changes that break clients.
pub const PROTO_MAJOR: u32 = 1;
/// Bumped for additions old clients can ignore.
pub const PROTO_MINOR: u32 = 0;
/// The longest request line accepted, in bytes, without its line ending.
pub const MAX_REQUEST_LEN: usize = 1024;

/// `Some(x)` if `x` is finite: the protocol's rule that a non-finite number is unknown, hence absent.
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}
