//! The daemon under test: `locd run --config FILE` as a child process.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

/// A running `locd run`; SIGTERM and reaped on drop.
pub struct Daemon {
    child: Child,
}

impl Daemon {
    /// Starts `locd run --config config` and waits for its socket to accept connections.
    pub fn start(locd: &Path, config: &Path, socket: &Path, log: &Path) -> anyhow::Result<Daemon> {
        let log_file = std::fs::File::create(log)?;
        let child = Command::new(locd)
            .arg("run")
            .arg("--config")
            .arg(config)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(log_file.try_clone()?)
            .stderr(log_file)
            .spawn()
            .with_context(|| format!("starting {}", locd.display()))?;
        let mut daemon = Daemon { child };
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            if std::os::unix::net::UnixStream::connect(socket).is_ok() {
                return Ok(daemon);
            }
            if let Some(status) = daemon.child.try_wait()? {
                bail!(
                    "locd exited with {status} before serving; its log:\n{}",
                    std::fs::read_to_string(log).unwrap_or_default()
                );
            }
            if Instant::now() > deadline {
                bail!("locd did not open {} within 15 s", socket.display());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGTERM, then waits up to 5 s for the exit; returns whether it exited 0.
    pub fn stop(&mut self) -> anyhow::Result<bool> {
        if let Some(pid) = rustix::process::Pid::from_raw(self.child.id() as i32) {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            if let Some(status) = self.child.try_wait()? {
                return Ok(status.success());
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                return Ok(false);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.stop();
        }
    }
}

/// Whether this build of locd accepts `config` (`locd check-config`); the error text if not.
pub fn check_config(locd: &Path, config: &Path) -> Result<(), String> {
    let out = Command::new(locd)
        .arg("check-config")
        .arg(config)
        .output()
        .map_err(|e| format!("running {}: {e}", locd.display()))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
    }
}
