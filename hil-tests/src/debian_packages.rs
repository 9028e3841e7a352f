//! Debian packages a test runs (gpsd and its clients), installed on first use so that `cargo test --workspace`
//! works on a fresh Debian machine as the README says. Installing needs root or password-less sudo; without either
//! the test fails with the command to run.

use std::process::{Command, Stdio};
use std::sync::Mutex;

/// One installer at a time: dpkg holds a lock, and two tests asking at once would otherwise race for it.
static INSTALLING: Mutex<()> = Mutex::new(());

fn installed(package: &str) -> bool {
    Command::new("dpkg-query")
        .args(["-W", "-f=${Status}", package])
        .stderr(Stdio::null())
        .output()
        .is_ok_and(|out| out.status.success() && out.stdout.ends_with(b"install ok installed"))
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|out| out.stdout.trim_ascii() == b"0")
}

/// Runs `apt-get ARGS` as root (directly, or through `sudo -n`); whether it succeeded.
fn apt_get(args: &[&str]) -> bool {
    let mut command = if is_root() {
        Command::new("apt-get")
    } else {
        let mut sudo = Command::new("sudo");
        sudo.args(["-n", "apt-get"]);
        sudo
    };
    command
        .env("DEBIAN_FRONTEND", "noninteractive")
        .args(args)
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Makes sure every package in `packages` is installed, installing the missing ones; panics naming the command to
/// run when that is not possible here.
pub fn ensure(packages: &[&str]) {
    let _one_at_a_time = INSTALLING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let missing: Vec<&str> = packages.iter().copied().filter(|p| !installed(p)).collect();
    if missing.is_empty() {
        return;
    }
    eprintln!("installing the Debian packages this test runs: {}", missing.join(" "));
    let mut install = vec!["install", "-y", "--no-install-recommends"];
    install.extend(&missing);
    let done = apt_get(&["update"]) && apt_get(&install) && missing.iter().all(|p| installed(p));
    assert!(
        done,
        "this test runs {}; install them with `sudo apt-get install {}` (it needs root or password-less sudo to \
         install them itself)",
        missing.join(", "),
        missing.join(" ")
    );
}
