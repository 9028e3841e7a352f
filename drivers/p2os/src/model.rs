//! Conversion factors of the Pioneer models, chosen by the subclass the robot names in its SYNC2 reply.
//!
//! Values are ARIA's parameter files for each model (the numbers, not the files). Lookup ignores case, since
//! firmwares differ (`P2AT8` versus `p2at8`). Every factor can be overridden ([`ModelOverrides`]), for a robot whose
//! FLASH or hardware differs from its model's defaults.

/// Where a sonar disc sits on the robot and where it points, in ARIA's robot frame: x forward, y to the left, from
/// the centre of rotation; heading counter-clockwise from straight ahead.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SonarPose {
    pub x_mm: f64,
    pub y_mm: f64,
    pub heading_deg: f64,
}

const fn sonar(x_mm: f64, y_mm: f64, heading_deg: f64) -> SonarPose {
    SonarPose {
        x_mm,
        y_mm,
        heading_deg,
    }
}

/// The Pioneer 2 AT's ring (ARIA's `p2at.p`), by disc number: eight in front from the left side to the right, eight
/// at the rear from the right side back round to the left.
pub const P2AT_SONAR: [SonarPose; 16] = [
    sonar(147.0, 136.0, 90.0),
    sonar(193.0, 119.0, 50.0),
    sonar(227.0, 79.0, 30.0),
    sonar(245.0, 27.0, 10.0),
    sonar(245.0, -27.0, -10.0),
    sonar(227.0, -79.0, -30.0),
    sonar(193.0, -119.0, -50.0),
    sonar(147.0, -136.0, -90.0),
    sonar(-144.0, -136.0, -90.0),
    sonar(-189.0, -119.0, -130.0),
    sonar(-223.0, -79.0, -150.0),
    sonar(-241.0, -27.0, -170.0),
    sonar(-241.0, 27.0, 170.0),
    sonar(-223.0, 79.0, 150.0),
    sonar(-189.0, 119.0, 130.0),
    sonar(-144.0, 136.0, 90.0),
];

/// The Pioneer 1's front array (ARIA's `pionat.p`), by disc number from the left side to the right.
pub const PIONAT_SONAR: [SonarPose; 7] = [
    sonar(100.0, 100.0, 90.0),
    sonar(120.0, 80.0, 30.0),
    sonar(130.0, 40.0, 15.0),
    sonar(130.0, 0.0, 0.0),
    sonar(130.0, -40.0, -15.0),
    sonar(120.0, -80.0, -30.0),
    sonar(100.0, -100.0, -90.0),
];

/// A model's conversion factors and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelParams {
    /// The subclass this set is for (lower case), or `generic`.
    pub subclass: &'static str,
    /// Radians per heading unit (THPOS, CONTROL).
    pub angle_conv: f64,
    /// Millimetres per position unit (XPOS, YPOS).
    pub dist_conv: f64,
    /// mm/s per wheel velocity unit.
    pub vel_conv: f64,
    /// mm per sonar range unit.
    pub range_conv: f64,
    /// Rotational velocity (rad/s) per half the wheel velocity difference (mm/s): the effective wheel separation of
    /// the skid-steer base is `2 / diff_conv` mm.
    pub diff_conv: f64,
    /// mm/s per VEL2 unit.
    pub vel2_divisor: f64,
    /// Top translational speed, mm/s.
    pub max_vel: f64,
    /// Top rotational speed, deg/s.
    pub max_rot_vel: f64,
    /// Baud rate ARIA switches to after connecting (0: stay at the connection's rate).
    pub switch_to_baud: u32,
    /// Whether the firmware has MOVE.
    pub has_move: bool,
    /// ARIA's RobotWidth, mm.
    pub width_mm: f64,
    /// ARIA's RobotLength, mm.
    pub length_mm: f64,
    /// The sonar discs, indexed by the disc number of the SIP's readings.
    pub sonar: &'static [SonarPose],
}

const P2AT: ModelParams = ModelParams {
    subclass: "p2at",
    angle_conv: 0.001534,
    dist_conv: 1.32,
    vel_conv: 1.0,
    range_conv: 0.268,
    diff_conv: 0.0034,
    vel2_divisor: 20.0,
    max_vel: 1200.0,
    max_rot_vel: 300.0,
    switch_to_baud: 38400,
    has_move: true,
    width_mm: 505.0,
    length_mm: 626.0,
    sonar: &P2AT_SONAR,
};

const PIONAT: ModelParams = ModelParams {
    subclass: "pionat",
    angle_conv: 0.0061359,
    dist_conv: 0.07,
    vel_conv: 2.5332,
    range_conv: 0.1734,
    diff_conv: 0.003333,
    vel2_divisor: 4.0,
    max_vel: 500.0,
    max_rot_vel: 100.0,
    switch_to_baud: 0,
    has_move: false,
    width_mm: 400.0,
    length_mm: 500.0,
    sonar: &PIONAT_SONAR,
};

const PION1: ModelParams = ModelParams {
    subclass: "pion1m",
    dist_conv: 0.05066,
    max_vel: 400.0,
    diff_conv: 0.00333,
    ..PIONAT
};

/// The known models.
pub const MODELS: [ModelParams; 10] = [
    PIONAT,
    PION1,
    ModelParams {
        subclass: "pion1x",
        ..PION1
    },
    ModelParams {
        subclass: "psos1m",
        ..PION1
    },
    ModelParams {
        subclass: "psos43m",
        ..PION1
    },
    P2AT,
    ModelParams {
        subclass: "p2at8",
        range_conv: 1.0,
        ..P2AT
    },
    ModelParams {
        subclass: "p2at8+",
        dist_conv: 0.465,
        range_conv: 1.0,
        ..P2AT
    },
    ModelParams {
        subclass: "p3at",
        dist_conv: 0.465,
        range_conv: 1.0,
        ..P2AT
    },
    ModelParams {
        subclass: "p3at-sh",
        dist_conv: 1.0,
        range_conv: 1.0,
        ..P2AT
    },
];

/// ARIA's defaults for a robot whose model is unknown.
pub const GENERIC: ModelParams = ModelParams {
    subclass: "generic",
    angle_conv: 0.001534,
    dist_conv: 1.0,
    vel_conv: 1.0,
    range_conv: 1.0,
    diff_conv: 0.0056,
    vel2_divisor: 20.0,
    max_vel: 0.0,
    max_rot_vel: 0.0,
    switch_to_baud: 38400,
    has_move: true,
    width_mm: 400.0,
    length_mm: 500.0,
    sonar: &[],
};

impl ModelParams {
    /// The model of `subclass`, ignoring case and surrounding spaces.
    pub fn lookup(subclass: &str) -> Option<ModelParams> {
        let wanted = subclass.trim();
        MODELS.iter().copied().find(|m| m.subclass.eq_ignore_ascii_case(wanted))
    }

    /// The model of `subclass`, or [`GENERIC`] if unknown.
    pub fn lookup_or_generic(subclass: &str) -> ModelParams {
        Self::lookup(subclass).unwrap_or(GENERIC)
    }

    /// Effective wheel separation implied by `diff_conv`, mm.
    pub fn effective_track_mm(&self) -> f64 {
        2.0 / self.diff_conv
    }
}

/// Per-factor replacements for a model's defaults; `None` keeps the model's value.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(deny_unknown_fields)
)]
pub struct ModelOverrides {
    /// Radians per heading unit.
    pub angle_conv: Option<f64>,
    /// Millimetres per position unit.
    pub dist_conv: Option<f64>,
    /// mm/s per wheel velocity unit.
    pub vel_conv: Option<f64>,
    /// mm per sonar range unit.
    pub range_conv: Option<f64>,
    /// rad/s of rotation per mm/s of half the wheel speed difference.
    pub diff_conv: Option<f64>,
    /// mm/s per VEL2 unit.
    pub vel2_divisor: Option<f64>,
    /// Commanded translational speed limit, mm/s.
    pub max_vel: Option<f64>,
    /// Commanded rotational speed limit, deg/s.
    pub max_rot_vel: Option<f64>,
}

impl ModelOverrides {
    pub fn apply(&self, m: ModelParams) -> ModelParams {
        ModelParams {
            angle_conv: self.angle_conv.unwrap_or(m.angle_conv),
            dist_conv: self.dist_conv.unwrap_or(m.dist_conv),
            vel_conv: self.vel_conv.unwrap_or(m.vel_conv),
            range_conv: self.range_conv.unwrap_or(m.range_conv),
            diff_conv: self.diff_conv.unwrap_or(m.diff_conv),
            vel2_divisor: self.vel2_divisor.unwrap_or(m.vel2_divisor),
            max_vel: self.max_vel.unwrap_or(m.max_vel),
            max_rot_vel: self.max_rot_vel.unwrap_or(m.max_rot_vel),
            ..m
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn case_insensitive_lookup_of_the_pioneer_ats() {
        assert_eq!(ModelParams::lookup("PionAT").unwrap().dist_conv, 0.07);
        assert_eq!(ModelParams::lookup("P2AT").unwrap().dist_conv, 1.32);
        assert_eq!(ModelParams::lookup("p2at8").unwrap().range_conv, 1.0);
        assert_eq!(ModelParams::lookup("P2AT8+").unwrap().dist_conv, 0.465);
        assert_eq!(ModelParams::lookup(" p3at ").unwrap().dist_conv, 0.465);
        assert_eq!(ModelParams::lookup("pionat").unwrap().vel_conv, 2.5332);
        assert_eq!(ModelParams::lookup("amigo"), None);
        assert_eq!(ModelParams::lookup_or_generic("amigo").subclass, "generic");
    }

    #[test]
    fn effective_tracks() {
        assert!((ModelParams::lookup("p2at").unwrap().effective_track_mm() - 588.2).abs() < 0.1);
        assert!((ModelParams::lookup("pionat").unwrap().effective_track_mm() - 600.06).abs() < 0.1);
    }

    #[test]
    fn sonar_rings_are_symmetric_about_the_robot_axis() {
        for (subclass, discs) in [("p2at", 16), ("p3at", 16), ("pionat", 7), ("pion1m", 7)] {
            let ring = ModelParams::lookup(subclass).unwrap().sonar;
            assert_eq!(ring.len(), discs, "{subclass}");
            for d in ring {
                let mirror = ring
                    .iter()
                    .find(|m| m.x_mm == d.x_mm && m.y_mm == -d.y_mm)
                    .unwrap_or_else(|| panic!("{subclass}: no mirror of {d:?}"));
                // Mirrored across the axis, a heading h becomes -h (the rear pair at +-170 and +-130 too).
                assert_eq!(mirror.heading_deg, -d.heading_deg, "{subclass}: {d:?}");
            }
        }
        assert_eq!(P2AT_SONAR[3], sonar(245.0, 27.0, 10.0));
        assert_eq!(PIONAT_SONAR[3].heading_deg, 0.0);
        assert!(GENERIC.sonar.is_empty());
    }

    #[test]
    fn overrides_replace_only_what_they_name() {
        let o = ModelOverrides {
            dist_conv: Some(0.5),
            ..ModelOverrides::default()
        };
        let m = o.apply(ModelParams::lookup("p2at").unwrap());
        assert_eq!(m.dist_conv, 0.5);
        assert_eq!(m.angle_conv, 0.001534);
        assert_eq!(m.subclass, "p2at");
    }
}
