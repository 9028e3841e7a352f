//! The robot's safety: the watchdog when the daemon hangs, a commanded stop before a SIGTERM exit.

use std::time::{Duration, Instant};

use rustix::process::Signal;

use crate::rig;
use crate::support::wait_blocking;

#[test]
fn the_robot_stops_when_the_daemon_hangs_and_is_stopped_before_a_sigterm_exit() {
    let (_scratch, emu, mut daemon, mut c) = rig("safety");

    // The daemon never drives; something else had the robot moving (a pendant, a previous command), and the
    // daemon's PULSEs keep its watchdog fed.
    emu.drive(300.0);
    wait_blocking(Duration::from_secs(5), || emu.speed() > 0.25).expect("the robot drives");

    // SIGSTOP: the daemon hangs; the robot's watchdog stops it 2 s after the last PULSE (sent at most 500 ms
    // before the signal).
    daemon.signal(Signal::STOP);
    let watchdog = wait_blocking(Duration::from_secs(4), || emu.rig.robot.stats().watchdog_stopped)
        .expect("the watchdog stops the robot of a hung daemon");
    let at_rest = wait_blocking(Duration::from_secs(3), || emu.speed().abs() < 1e-6).map(|d| d + watchdog);
    eprintln!("daemon hung: motors stopped {watchdog:?} after SIGSTOP, robot at rest after {at_rest:?}");
    assert!(
        (Duration::from_millis(1400)..Duration::from_millis(2600)).contains(&watchdog),
        "{watchdog:?}"
    );
    assert!(at_rest.is_some(), "still moving at {} m/s", emu.speed());
    daemon.signal(Signal::CONT);
    let (robot, took) = c.device_until("robot", Duration::from_secs(5), |d| d["state"] == "connected");
    eprintln!(
        "daemon resumed: robot connected {took:?} after SIGCONT ({} reconnects)",
        robot["reconnects"]
    );

    // SIGTERM while driving: the daemon commands the stop (STOP, VEL 0, RVEL 0) and CLOSEs the session, which
    // disables the motors, before it exits; the robot is at rest long before a watchdog would act.
    emu.drive(300.0);
    wait_blocking(Duration::from_secs(5), || emu.speed() > 0.25).expect("the robot drives again");
    let before = emu.rig.robot.stats();
    let sigterm = Instant::now();
    let (status, exit) = daemon.stop(Signal::TERM);
    // The CLOSE left before the exit; the emulator may take a moment on a loaded machine to read it.
    wait_blocking(Duration::from_secs(1), || emu.rig.robot.stats().closes > before.closes);
    let after = emu.rig.robot.stats();
    let rest = wait_blocking(Duration::from_secs(3), || emu.speed().abs() < 1e-6).map(|d| d + sigterm.elapsed());
    eprintln!("SIGTERM while driving at 0.3 m/s: exit {status} after {exit:?}, robot at rest after {rest:?}");
    assert_eq!(status.code(), Some(0), "{}", daemon.stderr());
    assert!(exit < Duration::from_secs(2), "{exit:?}");
    assert!(after.closes > before.closes, "no CLOSE before exit: {after:?}");
    assert!(!after.open);
    let rest = rest.expect("the robot stops after SIGTERM");
    assert!(rest < Duration::from_millis(1900), "at rest only after {rest:?}");
    assert_eq!(
        emu.rig.robot.stats().watchdog_stops,
        before.watchdog_stops,
        "stopped by the watchdog, not the daemon"
    );
}
