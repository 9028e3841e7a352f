//! The real `locd` binary under (emulated) systemd: readiness and watchdog notifications on `NOTIFY_SOCKET`, and a
//! socket handed over by socket activation (`LISTEN_FDS`, fd 3), which locd serves and never unlinks.

use std::io::{BufRead, BufReader};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::net::{UnixDatagram, UnixListener, UnixStream};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use locd::config::emulated::EmulatedConfig;
use locd::config::Config;

const LOCD: &str = env!("CARGO_BIN_EXE_locd");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("locd-e2e-sd-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A config with no device, the state in `dir`, and a socket path of its own that socket activation must override.
fn write_config(dir: &std::path::Path) -> PathBuf {
    let path = dir.join("locd.toml");
    EmulatedConfig::new(Config::default(), dir)
        .with(|c| c.server.socket = dir.join("configured.sock"))
        .write(&path)
        .unwrap();
    path
}

fn terminate(child: &mut Child) -> (Option<i32>, Duration) {
    let sent = Instant::now();
    let pid = rustix::process::Pid::from_raw(child.id() as i32).unwrap();
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).unwrap();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return (status.code(), sent.elapsed());
        }
        assert!(sent.elapsed() < Duration::from_secs(10), "no exit after SIGTERM");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Every datagram received until `until` matches or the deadline passes.
fn collect(notify: &UnixDatagram, until: impl Fn(&[String]) -> bool) -> Vec<String> {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut got = vec![];
    let mut buf = [0u8; 4096];
    while !until(&got) {
        assert!(Instant::now() < deadline, "notifications so far: {got:?}");
        if let Ok(n) = notify.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
    }
    got
}

#[test]
fn ready_status_watchdog_and_stopping_are_notified() {
    let dir = scratch("notify");
    let notify_path = dir.join("notify.sock");
    let notify = UnixDatagram::bind(&notify_path).unwrap();
    notify.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let mut child = Command::new(LOCD)
        .args(["run", "--config"])
        .arg(write_config(&dir))
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", "300000")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let got = collect(&notify, |g| g.iter().filter(|m| m.contains("WATCHDOG=1")).count() >= 4);
    let ready = got.iter().position(|m| m.contains("READY=1")).expect("READY sent");
    let first_ping = got.iter().position(|m| m.contains("WATCHDOG=1")).unwrap();
    assert!(
        got[ready].contains("STATUS="),
        "READY carries a STATUS line: {:?}",
        got[ready]
    );
    assert!(ready < first_ping, "READY before the first watchdog ping: {got:?}");
    // Four pings at half of 300 ms take about 450 ms or more; far faster would mean pinging blindly in a loop.
    assert!(
        started.elapsed() >= Duration::from_millis(300),
        "{:?}",
        started.elapsed()
    );
    let (code, took) = terminate(&mut child);
    assert_eq!(code, Some(0));
    assert!(took < Duration::from_secs(2));
    let rest = collect(&notify, |g| g.iter().any(|m| m.contains("STOPPING=1")));
    assert!(rest.iter().any(|m| m.contains("STOPPING=1")));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn socket_activation_is_served_and_left_in_place() {
    let dir = scratch("activation");
    let activated = dir.join("activated.sock");
    let listener = UnixListener::bind(&activated).unwrap();
    let raw = listener.as_raw_fd();
    let config = write_config(&dir);
    let mut command = Command::new("/bin/sh");
    // The shell's pid is the daemon's after exec, so LISTEN_PID=$$ names locd.
    command
        .arg("-c")
        .arg("LISTEN_PID=$$ LISTEN_FDS=1 LISTEN_FDNAMES=pose exec \"$0\" run --config \"$1\"")
        .arg(LOCD)
        .arg(&config)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    // SAFETY: between fork and exec only dup2 and fcntl run, which are async-signal-safe; fd 3 is where systemd puts
    // the first socket, without CLOEXEC so it survives both execs.
    unsafe {
        command.pre_exec(move || {
            let mut target = OwnedFd::from_raw_fd(3);
            let source = std::os::fd::BorrowedFd::borrow_raw(raw);
            // If the listener already is fd 3, dup2 is a no-op and its CLOEXEC would stay: clear it either way.
            let r = if raw == 3 {
                Ok(())
            } else {
                rustix::io::dup2(source, &mut target)
            }
            .and_then(|()| rustix::io::fcntl_setfd(&target, rustix::io::FdFlags::empty()));
            std::mem::forget(target);
            r.map_err(std::io::Error::from)
        });
    }
    let mut child = command.spawn().unwrap();
    drop(listener);
    let stream = UnixStream::connect(&activated).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut line = String::new();
    BufReader::new(&stream).read_line(&mut line).unwrap();
    assert!(line.contains("\"class\":\"VERSION\""), "{line:?}");
    assert!(
        !dir.join("configured.sock").exists(),
        "with a socket passed in, the configured path is not bound"
    );
    let (code, _) = terminate(&mut child);
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("socket activation"), "{stderr}");
    assert!(
        activated.exists(),
        "an activated socket belongs to systemd and is not unlinked"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
