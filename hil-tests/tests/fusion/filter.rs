//! The paper's filter against equations 8-12 written out again here with plain arrays.

// Index loops read like the matrix algebra they spell out.
#![allow(clippy::needless_range_loop)]

use locd::fusion::kalman::{LinearKalman, PaperModel};
use nalgebra::{SMatrix, SVector};

type M3 = [[f64; 3]; 3];

fn mul(a: &M3, b: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..3 {
                c[i][j] += a[i][k] * b[k][j];
            }
        }
    }
    c
}

fn transpose(a: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[j][i];
        }
    }
    c
}

fn add(a: &M3, b: &M3) -> M3 {
    let mut c = *a;
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] += b[i][j];
        }
    }
    c
}

/// Inverse by the adjugate.
fn inverse(m: &M3) -> M3 {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let mut inv = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let (r0, r1) = ((j + 1) % 3, (j + 2) % 3);
            let (c0, c1) = ((i + 1) % 3, (i + 2) % 3);
            inv[i][j] = (m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]) / det;
        }
    }
    inv
}

fn mv(a: &M3, x: &[f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i][0] * x[0] + a[i][1] * x[1] + a[i][2] * x[2])
}

#[test]
fn filter_matches_equations_8_to_12_written_independently() {
    let beta_l = 1.111 * 1.12 * 600.0;
    let q = [1.92, 1.92, 1e-4];
    let r = [0.832, 0.832, 1e-6];
    let phi: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0 / beta_l, 1.0 / beta_l, 0.0]];
    let qm: M3 = [[q[0], 0.0, 0.0], [0.0, q[1], 0.0], [0.0, 0.0, q[2]]];
    let rm: M3 = [[r[0], 0.0, 0.0], [0.0, r[1], 0.0], [0.0, 0.0, r[2]]];
    let ident: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

    let model = PaperModel::new(beta_l, q, r);
    let p0 = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::from(q));
    let mut kf = LinearKalman::new(SVector::zeros(), p0);
    let (mut x, mut p): ([f64; 3], M3) = ([0.0; 3], qm);

    for k in 0..500 {
        let s = k as f64;
        // A robot speeding up, turning left, then right, with encoder and gyro noise of deterministic form.
        let v = (s * 2.0).min(400.0);
        let w = 0.3 * (s / 60.0).sin();
        let z = [
            v - w * beta_l / 2.0 + 1.3 * (s * 1.7).sin(),
            v + w * beta_l / 2.0 + 1.1 * (s * 2.3).cos(),
            w + 0.002 * (s * 3.1).sin(),
        ];
        // Equation 8 and 9.
        x = mv(&phi, &x);
        p = add(&mul(&mul(&phi, &p), &transpose(&phi)), &qm);
        // Equation 10: K = P (P + R)^-1.
        let gain = mul(&p, &inverse(&add(&p, &rm)));
        // Equation 11 with r = z - x (H = I).
        let resid = [z[0] - x[0], z[1] - x[1], z[2] - x[2]];
        let kr = mv(&gain, &resid);
        x = [x[0] + kr[0], x[1] + kr[1], x[2] + kr[2]];
        // Equation 12: P = (I - K) P.
        let mut i_k = ident;
        for i in 0..3 {
            for j in 0..3 {
                i_k[i][j] -= gain[i][j];
            }
        }
        p = mul(&i_k, &p);

        model.step(&mut kf, &SVector::from(z), 1.0).unwrap();
        for i in 0..3 {
            assert!(
                (kf.x[i] - x[i]).abs() < 1e-9,
                "step {k}: x[{i}] {} vs {}",
                kf.x[i],
                x[i]
            );
            for j in 0..3 {
                assert!(
                    (kf.p[(i, j)] - p[i][j]).abs() < 1e-9,
                    "step {k}: P[{i}][{j}] {} vs {}",
                    kf.p[(i, j)],
                    p[i][j]
                );
            }
        }
    }
    // The filter did something: the yaw rate follows the gyro, not the wheels.
    assert!(kf.x[2].abs() > 0.01);
}
