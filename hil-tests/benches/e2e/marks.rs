//! The clients of the MARK-flood cases: one that polls `?POSE;` and times each answer, and flooders that send
//! `?MARK` at a fixed rate each and count how the daemon answered.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;
use tokio_util::sync::CancellationToken;

/// Flooding clients, and each one's marks per second: the issue's flood, within the per-client request limit.
pub const FLOODERS: usize = 10;
pub const MARKS_PER_SECOND: f64 = 40.0;
/// How often the poller asks for the pose.
const POLL: Duration = Duration::from_millis(20);

/// Sends `?POSE;` every [`POLL`] until `stop`; returns each round trip, seconds.
pub async fn poll_pose(socket: PathBuf, stop: CancellationToken) -> anyhow::Result<Vec<f64>> {
    let stream = UnixStream::connect(&socket).await?;
    let (rx, mut tx) = stream.into_split();
    let mut lines = BufReader::new(rx).lines();
    let mut ticks = tokio::time::interval(POLL);
    let mut rtts = Vec::new();
    loop {
        tokio::select! {
            _ = stop.cancelled() => return Ok(rtts),
            _ = ticks.tick() => {}
        }
        let sent = Instant::now();
        tx.write_all(b"?POSE;\n").await?;
        loop {
            let line = lines.next_line().await?.context("the daemon closed the poller")?;
            if line.starts_with(r#"{"class":"POSE""#) {
                break;
            }
        }
        rtts.push(sent.elapsed().as_secs_f64());
    }
}

/// How one flooder's marks were answered.
#[derive(Clone, Copy, Debug, Default)]
pub struct FloodLog {
    pub sent: usize,
    pub stored: usize,
    /// Refused by the limit on marks across clients.
    pub rate_limited: usize,
    /// Refused because the store holds its maximum.
    pub full: usize,
    /// Any other answer (an ERROR of another kind).
    pub other: usize,
    /// The connection ended before `stop`.
    pub disconnected: bool,
}

impl FloodLog {
    pub fn add(&mut self, other: &FloodLog) {
        self.sent += other.sent;
        self.stored += other.stored;
        self.rate_limited += other.rate_limited;
        self.full += other.full;
        self.other += other.other;
        self.disconnected |= other.disconnected;
    }
}

/// Sends [`MARKS_PER_SECOND`] marks with labels of its own until `stop`, reading every answer.
pub async fn flood(socket: PathBuf, id: usize, stop: CancellationToken) -> anyhow::Result<FloodLog> {
    let stream = UnixStream::connect(&socket).await?;
    let (rx, mut tx) = stream.into_split();
    let mut lines = BufReader::new(rx).lines();
    let mut ticks = tokio::time::interval(Duration::from_secs_f64(1.0 / MARKS_PER_SECOND));
    let mut log = FloodLog::default();
    loop {
        tokio::select! {
            _ = stop.cancelled() => return Ok(log),
            _ = ticks.tick() => {
                tx.write_all(format!("?MARK={{\"label\":\"flood {id} {}\"}}\n", log.sent).as_bytes()).await?;
                log.sent += 1;
            }
            line = lines.next_line() => {
                let Some(line) = line? else {
                    log.disconnected = true;
                    return Ok(log);
                };
                if line.starts_with(r#"{"class":"MARK""#) {
                    log.stored += 1;
                } else if line.contains("too many marks") {
                    log.rate_limited += 1;
                } else if line.contains("landmark store full") {
                    log.full += 1;
                } else if !line.starts_with(r#"{"class":"VERSION""#) {
                    log.other += 1;
                }
            }
        }
    }
}
