//! The pose socket's protocol: gpsd-shaped JSON lines.
//!
//! The server speaks first with a VERSION object; a client sends requests `?NAME;` or `?NAME={json}` (one per line);
//! every reply is one JSON object with a `class`, terminated by CR LF. No reply ever contains `null`: an unknown value
//! is left out, and a float that is not finite counts as unknown. The full description is docs/protocol.md.
//!
//! This module is pure: request parsing and reply building, no sockets. The server (`crate::server`) does the I/O.

pub mod nav;
pub mod reply;
pub mod request;
pub mod snapshot;
pub mod tpv;
pub mod tpv_cadence;

/// Bumped for changes that break clients.
pub const PROTO_MAJOR: u32 = 1;
/// Bumped for additions old clients can ignore.
pub const PROTO_MINOR: u32 = 0;
/// The gpsd release whose protocol the gpsd-compatible (TCP) listener speaks, the default of `[server]
/// gpsd_release`: gpsd's own clients (cgps) warn when the daemon's release differs from theirs.
pub const GPSD_RELEASE: &str = "3.22";
/// gpsd's protocol version of that release, which the TCP listener's VERSION reports.
pub const GPSD_PROTO_MAJOR: u32 = 3;
pub const GPSD_PROTO_MINOR: u32 = 14;
/// The longest request line accepted, in bytes, without its line ending.
pub const MAX_REQUEST_LEN: usize = 1024;

/// `Some(x)` if `x` is finite: the protocol's rule that a non-finite number is unknown, hence absent.
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}
