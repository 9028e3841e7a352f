//! Calibration of the paper's section 2 and of the gyro bias, as least-squares fits on recorded data.
//! The file formats are in docs/calibration.md; parsing is here (text in, values out) so it is tested without files.

use crate::measurement::Measurement;
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum CalibrationError {
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
    #[error("{0}")]
    Fit(String),
}

/// A wheel pair named in an alpha file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
    /// The line does not say; it counts for both.
    Both,
}

/// One alpha bench reading: encoder speed and tachometer (true) speed, mm/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedPair {
    pub side: Side,
    pub encoder: f64,
    pub tachometer: f64,
}

/// One measured turn: angle predicted from the encoders and angle actually turned, degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TurnPair {
    pub predicted: f64,
    pub measured: f64,
}

/// Least-squares factor through the origin, y = k x, with its fit quality.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fit {
    pub factor: f64,
    /// RMS of y - k x, in y's unit
    pub residual_rms: f64,
    /// 1-sigma uncertainty of k from the residuals
    pub factor_sigma: f64,
    pub n: usize,
}

/// Mean and spread of a stationary gyro recording, deg/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BiasFit {
    pub mean: f64,
    /// sample standard deviation
    pub spread: f64,
    /// standard error of the mean (white-noise assumption)
    pub mean_sigma: f64,
    pub n: usize,
}

fn fields(line: &str) -> Vec<&str> {
    line.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|f| !f.is_empty())
        .collect()
}

fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty())
}

fn number(line: usize, field: &str, what: &str) -> Result<f64, CalibrationError> {
    match field.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(CalibrationError::Line {
            line,
            message: format!("{what} `{field}` is not a finite number"),
        }),
    }
}

/// Parses an alpha file: `[left|right] ENCODER_MM_S TACHOMETER_MM_S` per line.
pub fn parse_speed_pairs(text: &str) -> Result<Vec<SpeedPair>, CalibrationError> {
    let mut out = Vec::new();
    for (line, l) in content_lines(text) {
        let f = fields(l);
        let (side, rest) = match f.first().map(|s| s.to_ascii_lowercase()) {
            Some(s) if s == "left" => (Side::Left, &f[1..]),
            Some(s) if s == "right" => (Side::Right, &f[1..]),
            _ => (Side::Both, &f[..]),
        };
        if rest.len() != 2 {
            return Err(CalibrationError::Line {
                line,
                message: format!("expected `[left|right] encoder tachometer`, got {} fields", f.len()),
            });
        }
        out.push(SpeedPair {
            side,
            encoder: number(line, rest[0], "encoder speed")?,
            tachometer: number(line, rest[1], "tachometer speed")?,
        });
    }
    Ok(out)
}

/// Parses a beta file: `PREDICTED_DEG MEASURED_DEG` per line.
pub fn parse_turn_pairs(text: &str) -> Result<Vec<TurnPair>, CalibrationError> {
    let mut out = Vec::new();
    for (line, l) in content_lines(text) {
        let f = fields(l);
        if f.len() != 2 {
            return Err(CalibrationError::Line {
                line,
                message: format!("expected `predicted measured`, got {} fields", f.len()),
            });
        }
        out.push(TurnPair {
            predicted: number(line, f[0], "predicted angle")?,
            measured: number(line, f[1], "measured angle")?,
        });
    }
    Ok(out)
}

/// Parses a gyro recording: each line a rate in deg/s, or a measurement JSON line (`locd replay` format) of which
/// the gyro samples are taken (saturated samples skipped, other kinds ignored).
pub fn parse_gyro_samples(text: &str) -> Result<Vec<f64>, CalibrationError> {
    let mut out = Vec::new();
    for (line, l) in content_lines(text) {
        if l.starts_with('{') {
            match serde_json::from_str::<Measurement>(l) {
                Ok(Measurement::Gyro(g)) if !g.saturated => {
                    if !g.rate.is_finite() {
                        return Err(CalibrationError::Line {
                            line,
                            message: "gyro rate is not finite".into(),
                        });
                    }
                    out.push(g.rate)
                }
                Ok(_) => {}
                Err(e) => {
                    return Err(CalibrationError::Line {
                        line,
                        message: format!("not a measurement: {e}"),
                    })
                }
            }
        } else {
            let f = fields(l);
            if f.len() != 1 {
                return Err(CalibrationError::Line {
                    line,
                    message: format!("expected one rate, got {} fields", f.len()),
                });
            }
            out.push(number(line, f[0], "rate")?);
        }
    }
    Ok(out)
}

/// Least squares of y = k x through the origin.
pub fn fit_through_origin(pairs: impl IntoIterator<Item = (f64, f64)>) -> Result<Fit, CalibrationError> {
    let pairs: Vec<(f64, f64)> = pairs.into_iter().collect();
    let sxx: f64 = pairs.iter().map(|(x, _)| x * x).sum();
    let sxy: f64 = pairs.iter().map(|(x, y)| x * y).sum();
    if pairs.is_empty() || sxx <= 0.0 {
        return Err(CalibrationError::Fit("no data with a non-zero reading to fit".into()));
    }
    let k = sxy / sxx;
    let sse: f64 = pairs.iter().map(|(x, y)| (y - k * x).powi(2)).sum();
    let n = pairs.len();
    let dof = n.saturating_sub(1).max(1) as f64;
    Ok(Fit {
        factor: k,
        residual_rms: (sse / n as f64).sqrt(),
        factor_sigma: (sse / dof / sxx).sqrt(),
        n,
    })
}

/// The alpha factors: tachometer = alpha * encoder, for the left pair, the right pair, and both together.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AlphaFits {
    pub left: Option<Fit>,
    pub right: Option<Fit>,
    pub both: Fit,
}

pub fn fit_alpha(pairs: &[SpeedPair]) -> Result<AlphaFits, CalibrationError> {
    let side = |s: Side| {
        let v: Vec<(f64, f64)> = pairs
            .iter()
            .filter(|p| p.side == s || p.side == Side::Both)
            .map(|p| (p.encoder, p.tachometer))
            .collect();
        (pairs.iter().any(|p| p.side == s))
            .then(|| fit_through_origin(v))
            .transpose()
    };
    Ok(AlphaFits {
        left: side(Side::Left)?,
        right: side(Side::Right)?,
        both: fit_through_origin(pairs.iter().map(|p| (p.encoder, p.tachometer)))?,
    })
}

/// beta from turns, as the paper defines it (on encoder speeds): measured = predicted / beta, so beta = 1 / k of
/// the least-squares fit measured = k predicted. The predicted angles are those of the raw encoder speeds with the
/// nominal axle (the robot's own odometry); if they were computed from speeds already multiplied by an alpha, pass
/// that alpha and the predictions are divided by it first.
pub fn fit_beta(turns: &[TurnPair], alpha_of_prediction: f64) -> Result<(f64, Fit), CalibrationError> {
    let fit = fit_through_origin(turns.iter().map(|t| (t.predicted / alpha_of_prediction, t.measured)))?;
    if fit.factor <= 0.0 {
        return Err(CalibrationError::Fit(
            "measured turns go the other way than predicted".into(),
        ));
    }
    Ok((1.0 / fit.factor, fit))
}

pub fn fit_gyro_bias(samples: &[f64]) -> Result<BiasFit, CalibrationError> {
    let n = samples.len();
    if n < 2 {
        return Err(CalibrationError::Fit(format!("need at least 2 gyro samples, got {n}")));
    }
    let mean = samples.iter().sum::<f64>() / n as f64;
    let spread = (samples.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    Ok(BiasFit {
        mean,
        spread,
        mean_sigma: spread / (n as f64).sqrt(),
        n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_parse_with_comments_commas_and_sides() {
        let p = parse_speed_pairs("# bench\nleft 100, 111.0\nright 200 218 # note\n150 165\n").unwrap();
        assert_eq!(p.len(), 3);
        assert_eq!(
            p[0],
            SpeedPair {
                side: Side::Left,
                encoder: 100.0,
                tachometer: 111.0
            }
        );
        assert_eq!(p[2].side, Side::Both);
        let e = parse_speed_pairs("100 1x1\n").unwrap_err();
        assert_eq!(
            e,
            CalibrationError::Line {
                line: 1,
                message: "tachometer speed `1x1` is not a finite number".into()
            }
        );
        assert!(parse_turn_pairs("200 180\n\n1 2 3\n")
            .unwrap_err()
            .to_string()
            .starts_with("line 3:"));
        let g = parse_gyro_samples(
            "0.41\n{\"t\":0.1,\"kind\":\"gyro\",\"rate\":0.39}\n{\"t\":0.1,\"kind\":\"wheels\",\"left\":0,\"right\":0}\n",
        )
        .unwrap();
        assert_eq!(g, vec![0.41, 0.39]);
    }

    #[test]
    fn the_papers_200_for_180_turn_gives_beta_1_11() {
        let (beta, fit) = fit_beta(
            &[TurnPair {
                predicted: 200.0,
                measured: 180.0,
            }],
            1.0,
        )
        .unwrap();
        assert!((beta - 200.0 / 180.0).abs() < 1e-12);
        assert_eq!(fit.residual_rms, 0.0);
    }

    #[test]
    fn degenerate_data_is_an_error() {
        assert!(fit_through_origin([(0.0, 1.0)]).is_err());
        assert!(fit_gyro_bias(&[0.4]).is_err());
        assert!(fit_beta(
            &[TurnPair {
                predicted: 90.0,
                measured: -80.0
            }],
            1.0
        )
        .is_err());
    }
}
