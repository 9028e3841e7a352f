//! Watching clients on the pose socket, each stamping every line it reads, and the daemon's clock origin.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;
use tokio_util::sync::CancellationToken;

/// One received POSE: when its last byte was read, and its `t` (daemon clock, seconds).
#[derive(Clone, Copy, Debug)]
pub struct Received {
    pub at: Instant,
    pub t: f64,
}

/// What one client saw.
#[derive(Debug, Default)]
pub struct ClientLog {
    pub poses: Vec<Received>,
    /// The connection ended before the client was stopped.
    pub disconnected: bool,
}

impl ClientLog {
    /// Which of this client's poses first includes a frame: `origin` puts the poses' daemon times on this
    /// process's clock, within `tolerance` (the clock sync error and rounding).
    pub fn matcher(&self, origin: Instant, tolerance: Duration) -> PoseMatcher<'_> {
        // The newest daemon time seen so far on this connection, on this process's clock.
        let mut newest = origin;
        let reached = self
            .poses
            .iter()
            .map(|p| {
                newest = newest.max(origin + Duration::from_secs_f64(p.t.max(0.0)));
                newest
            })
            .collect();
        PoseMatcher {
            poses: &self.poses,
            reached,
            tolerance,
        }
    }
}

/// A client's poses indexed for [`PoseMatcher::receipt`].
pub struct PoseMatcher<'a> {
    poses: &'a [Received],
    reached: Vec<Instant>,
    tolerance: Duration,
}

impl PoseMatcher<'_> {
    /// When the client received the first pose that includes a frame written at `written` whose daemon time is
    /// `included_at` (on this process's clock): the first pose whose time has reached it, received after the write.
    /// `None` if no pose did.
    pub fn receipt(&self, written: Instant, included_at: Instant) -> Option<Instant> {
        let by_time = self.reached.partition_point(|r| *r + self.tolerance < included_at);
        let after_write = self.poses.partition_point(|p| p.at < written);
        self.poses.get(by_time.max(after_write)).map(|p| p.at)
    }
}

/// The `"t":` member of a POSE line, without a full JSON parse (the benchmark must not slow the clients down).
fn pose_t(line: &[u8]) -> Option<f64> {
    if !line.starts_with(br#"{"class":"POSE""#) {
        return None;
    }
    let at = line.windows(4).position(|w| w == br#""t":"#)? + 4;
    let rest = &line[at..];
    let end = rest.iter().position(|b| *b == b',' || *b == b'}')?;
    std::str::from_utf8(&rest[..end]).ok()?.parse().ok()
}

/// Connects, reads the VERSION banner, enables the pose stream and records every POSE until `stop`.
pub async fn watch(socket: PathBuf, stop: CancellationToken) -> anyhow::Result<ClientLog> {
    let mut stream = UnixStream::connect(&socket)
        .await
        .with_context(|| format!("connecting to {}", socket.display()))?;
    stream.write_all(b"?WATCH={\"enable\":true,\"pose\":true}\n").await?;
    let mut log = ClientLog::default();
    let mut buf = vec![0u8; 64 * 1024];
    let mut pending: Vec<u8> = Vec::new();
    loop {
        let n = tokio::select! {
            _ = stop.cancelled() => return Ok(log),
            n = stream.read(&mut buf) => n?,
        };
        let at = Instant::now();
        if n == 0 {
            log.disconnected = true;
            return Ok(log);
        }
        pending.extend_from_slice(&buf[..n]);
        let mut start = 0;
        while let Some(nl) = pending[start..].iter().position(|b| *b == b'\n') {
            if let Some(t) = pose_t(&pending[start..start + nl]) {
                log.poses.push(Received { at, t });
            }
            start += nl + 1;
        }
        pending.drain(..start);
    }
}

/// The daemon's clock origin on this process's clock, and the uncertainty (half the round trip) of the estimate.
pub async fn daemon_origin(socket: &Path) -> anyhow::Result<(Instant, Duration)> {
    let stream = UnixStream::connect(socket).await?;
    let (rx, mut tx) = stream.into_split();
    let mut lines = BufReader::new(rx).lines();
    let mut best: Option<(Instant, Duration)> = None;
    for _ in 0..20 {
        let sent = Instant::now();
        tx.write_all(b"?STATUS;\n").await?;
        let uptime = loop {
            let line = lines.next_line().await?.context("daemon closed the socket")?;
            if line.starts_with(r#"{"class":"STATUS""#) {
                let v: serde_json::Value = serde_json::from_str(&line)?;
                break v["uptime"].as_f64().context("STATUS without uptime")?;
            }
        };
        let rtt = sent.elapsed();
        let mid = sent + rtt / 2;
        if best.is_none_or(|(_, b)| rtt / 2 < b) {
            let Some(origin) = mid.checked_sub(Duration::from_secs_f64(uptime)) else {
                bail!("daemon uptime {uptime} s is older than this process's clock");
            };
            best = Some((origin, rtt / 2));
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    best.context("no STATUS reply")
}

#[cfg(test)]
mod tests {
    #[test]
    fn reads_t() {
        assert_eq!(super::pose_t(br#"{"class":"POSE","t":12.5,"local":{}}"#), Some(12.5));
        assert_eq!(super::pose_t(br#"{"class":"TPV","t":1}"#), None);
    }
}
