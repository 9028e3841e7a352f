//! The calibration commands recover the emulated robot's alpha and beta within 1 % from data the world produces:
//! a wheels-in-the-air bench with a tachometer, and measured turns.

use super::support::{paper_robot, turn, wait};
use hil_tests::sensors::encoders::wheel_speeds;
use hil_tests::trajectory::{ProfileLimits, Segment, Trajectory};
use hil_tests::world::{RobotSettings, World};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn locd(args: &[&str]) -> String {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_locd"))
        .args(args)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn value(report: &str, key: &str) -> f64 {
    let line = report
        .lines()
        .find(|l| l.starts_with(&format!("{key} = ")))
        .unwrap_or_else(|| panic!("{key} in {report}"));
    line.split('=').nth(1).unwrap().trim().parse().unwrap()
}

fn temp(name: &str, text: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("locd-cal-{}-{name}", std::process::id()));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn alpha_from_a_tachometer_bench() {
    // Wheels in the air: no slip; the left side reads 12 % slow, the right 10 %.
    let robot = RobotSettings {
        alpha_left: 1.12,
        alpha_right: 1.10,
        slip_sigma: 0.0,
        turn_slip_sigma: 0.0,
        ..paper_robot()
    };
    let mut file = String::from("# side encoder_mm_s tachometer_mm_s\n");
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let tach_noise = Normal::new(0.0, 0.005).unwrap();
    for (i, speed) in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6].iter().enumerate() {
        let traj = Trajectory {
            segments: vec![Segment::Straight {
                distance: 4.0,
                speed: *speed,
            }],
            limits: ProfileLimits::default(),
        };
        let mut w = World::scripted(robot, traj, i as u64);
        // Read at cruise: 2 s in, ten 100 ms SIP intervals.
        w.advance_to(0.5 + speed / 0.3 + 0.5, 0.001);
        for _ in 0..10 {
            let a = w.encoder_snapshot();
            w.advance_to(w.time() + 0.1, 0.001);
            let r = wheel_speeds(&a, &w.encoder_snapshot(), robot.quantization_mm_s);
            let t = w.truth();
            // The tachometer reads the wheel's RPM: true surface speed, with 0.5 % reading noise.
            file += &format!(
                "left {:.2} {:.2}\n",
                r.left,
                t.v_left * 1000.0 * (1.0 + tach_noise.sample(&mut rng))
            );
            file += &format!(
                "right {:.2} {:.2}\n",
                r.right,
                t.v_right * 1000.0 * (1.0 + tach_noise.sample(&mut rng))
            );
        }
    }
    let path = temp("alpha", &file);
    let report = locd(&["calibrate", "alpha", path.to_str().unwrap()]);
    eprintln!("{report}");
    let (l, r) = (value(&report, "alpha_left"), value(&report, "alpha_right"));
    assert!((l / 1.12 - 1.0).abs() < 0.01, "{report}");
    assert!((r / 1.10 - 1.0).abs() < 0.01, "{report}");
    std::fs::remove_file(path).unwrap();
}

#[test]
fn beta_from_measured_turns() {
    // Turns on the floor, with the paper robot's turn slip; predicted by the firmware's odometry (nominal axle),
    // measured by the world's truth (a protractor).
    let robot = paper_robot();
    let mut file = String::from("# predicted_deg measured_deg\n");
    for (i, angle) in [
        90.0, -90.0, 180.0, -180.0, 270.0, -270.0, 360.0, -360.0, 180.0, -180.0, 360.0, -360.0,
    ]
    .iter()
    .enumerate()
    {
        let traj = Trajectory {
            segments: vec![wait(0.5), turn(*angle), wait(0.5)],
            limits: ProfileLimits::default(),
        };
        let duration = traj.duration();
        let mut w = World::scripted(robot, traj, 100 + i as u64);
        w.advance_to(duration, 0.001);
        file += &format!(
            "{:.2} {:.2}\n",
            w.odometry().heading().to_degrees(),
            w.truth().theta.to_degrees()
        );
    }
    let path = temp("beta", &file);
    let report = locd(&["calibrate", "beta", path.to_str().unwrap()]);
    eprintln!("{report}");
    let beta = value(&report, "beta");
    assert!((beta / (200.0 / 180.0) - 1.0).abs() < 0.01, "{report}\n{file}");
    std::fs::remove_file(path).unwrap();
}

#[test]
fn gyro_bias_of_a_stationary_recording() {
    let mut file = String::new();
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let noise = Normal::new(0.0, 0.05).unwrap();
    for k in 0..1000 {
        file += &format!(
            "{{\"t\":{},\"kind\":\"gyro\",\"rate\":{}}}\n",
            k as f64 * 0.01,
            0.4 + noise.sample(&mut rng)
        );
    }
    let path = temp("gyro", &file);
    let report = locd(&["calibrate", "gyro-bias", path.to_str().unwrap()]);
    eprintln!("{report}");
    let mean: f64 = report
        .split("gyro bias = ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((mean - 0.4).abs() < 0.01, "{report}");
    std::fs::remove_file(path).unwrap();
}
