//! Re-checks a synthesis certificate with code that shares nothing with the synthesis path.
//!
//! The gains come from the real binary's JSON output. Everything else is rebuilt here from the
//! paper's text: the vertices from the printed epsilon patterns (Section 3) and the LMIs of
//! Lemma 1, 2 and 3, judged by a hand-written Cholesky factorisation (a symmetric matrix is
//! positive definite with margin m iff S - m I has a Cholesky factor), not by eigenvalues or any
//! code of the crate.

use crate::common::{fixture, run_cli};
use serde_json::Value;

type M = Vec<Vec<f64>>;

fn mat(v: &Value) -> M {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect()
}

fn mul(a: &M, b: &M) -> M {
    let (n, k, m) = (a.len(), b.len(), b[0].len());
    (0..n).map(|i| (0..m).map(|j| (0..k).map(|l| a[i][l] * b[l][j]).sum()).collect()).collect()
}

fn tr(a: &M) -> M {
    (0..a[0].len()).map(|j| (0..a.len()).map(|i| a[i][j]).collect()).collect()
}

fn lin(terms: &[(f64, &M)]) -> M {
    let (n, m) = (terms[0].1.len(), terms[0].1[0].len());
    (0..n).map(|i| (0..m).map(|j| terms.iter().map(|(c, x)| c * x[i][j]).sum()).collect()).collect()
}

/// True when `s - margin I` is positive definite, by an explicit Cholesky factorisation.
fn positive_definite(s: &M, margin: f64) -> bool {
    let n = s.len();
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..=i {
            let sym = 0.5 * (s[i][j] + s[j][i]) - if i == j { margin } else { 0.0 };
            let sum: f64 = sym - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if sum <= 0.0 {
                    return false;
                }
                l[i][i] = sum.sqrt();
            } else {
                l[i][j] = sum / l[j][j];
            }
        }
    }
    true
}

fn neg(m: &M) -> M {
    lin(&[(-1.0, m)])
}

/// The paper's vertices for the paper's box, from the printed epsilons.
fn vertices(v_min: f64, v_max: f64, w_max: f64, e_max: f64, theta: f64) -> Vec<(M, M)> {
    let mu_min = v_min * theta.sin() / theta;
    (1..=16)
        .map(|i: usize| {
            let e1 = if i <= 8 { 1.0 } else { -1.0 };
            let e3 = if [3, 4, 7, 8, 11, 12, 15, 16].contains(&i) { 1.0 } else { -1.0 };
            let e4 = if i % 2 == 1 { 1.0 } else { -1.0 };
            let mu = if (1..=4).contains(&i) || (9..=12).contains(&i) { mu_min } else { v_max };
            let a = vec![vec![0.0, -e1 * w_max, 0.0], vec![e1 * w_max, 0.0, mu], vec![0.0, 0.0, 0.0]];
            let b = vec![vec![-1.0, e3 * e_max], vec![0.0, e4 * e_max], vec![0.0, -1.0]];
            (a, b)
        })
        .collect()
}

#[test]
fn a_feasible_variant_is_certified_and_its_certificate_rechecks_independently() {
    let path = fixture("paper-feasible/request.json");
    let (code, out, err) = run_cli(&["synth", path.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out["status"], "certified");
    assert_eq!(out["certificate"]["holds"], true);
    let margin = out["certificate"]["controller"]["margin"].as_f64().unwrap();
    assert!(margin > 0.0);

    let req: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let (gamma, sigma2) =
        (req["decay_rate"].as_f64().unwrap(), req["input_limit"]["sigma_squared"].as_f64().unwrap());
    let alpha = req["observer"]["decay_rate"].as_f64().unwrap();
    let e0: Vec<f64> =
        req["input_limit"]["initial_error"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let verts = vertices(0.0138, 0.755, 2.5529, 0.1, std::f64::consts::FRAC_PI_2);

    let x = mat(&out["controller"]["lyapunov_x"]);
    let f: Vec<M> = out["controller"]["gains"].as_array().unwrap().iter().map(mat).collect();
    let p = mat(&out["observer"]["lyapunov_p"]);
    let k: Vec<M> = out["observer"]["gains"].as_array().unwrap().iter().map(mat).collect();
    assert_eq!((f.len(), k.len()), (16, 16));

    // Lemma 1 with M_j = F_j X: Y_ij = X A_i' + A_i X - M_j' B_i' - B_i M_j + gamma X.
    let y = |i: usize, j: usize| {
        let (a, b) = &verts[i];
        let ax = mul(a, &x);
        let bm = mul(b, &mul(&f[j], &x));
        lin(&[(1.0, &ax), (1.0, &tr(&ax)), (-1.0, &bm), (-1.0, &tr(&bm)), (gamma, &x)])
    };
    assert!(positive_definite(&x, margin));
    for i in 0..16 {
        assert!(positive_definite(&neg(&y(i, i)), margin), "Y_{i}{i}");
        for j in (0..16).filter(|&j| j != i) {
            let pair = lin(&[(2.0 / 15.0, &y(i, i)), (1.0, &y(i, j)), (1.0, &y(j, i))]);
            assert!(positive_definite(&neg(&pair), margin), "pair {i},{j}");
        }
    }
    // Lemma 2.
    let mut init = vec![vec![1.0, e0[0], e0[1], e0[2]]];
    for r in 0..3 {
        init.push(vec![e0[r], x[r][0], x[r][1], x[r][2]]);
    }
    assert!(positive_definite(&init, margin));
    for fi in &f {
        let m = mul(fi, &x);
        let mut block = vec![vec![0.0; 5]; 5];
        for r in 0..3 {
            for c in 0..3 {
                block[r][c] = x[r][c];
            }
            for c in 0..2 {
                block[r][3 + c] = m[c][r];
                block[3 + c][r] = m[c][r];
            }
        }
        block[3][3] = sigma2;
        block[4][4] = sigma2;
        assert!(positive_definite(&block, margin));
    }
    // Lemma 3 with decay rate: (A_i - K_j)' P + P (A_i - K_j) + 2 alpha P < 0.
    let yo = |i: usize, j: usize| {
        let g = mul(&p, &lin(&[(1.0, &verts[i].0), (-1.0, &k[j])]));
        lin(&[(1.0, &g), (1.0, &tr(&g)), (2.0 * alpha, &p)])
    };
    assert!(positive_definite(&p, margin));
    for i in 0..16 {
        assert!(positive_definite(&neg(&yo(i, i)), margin));
        for j in (0..16).filter(|&j| j != i) {
            let pair = lin(&[(2.0 / 15.0, &yo(i, i)), (1.0, &yo(i, j)), (1.0, &yo(j, i))]);
            assert!(positive_definite(&neg(&pair), margin));
        }
    }
    // A sanity check on the checker itself: a gain edited to destabilise rule 1 must fail.
    let mut bad = f.clone();
    bad[0][0][0] = 5.0;
    let ax = mul(&verts[0].0, &x);
    let bm = mul(&verts[0].1, &mul(&bad[0], &x));
    let y11 = lin(&[(1.0, &ax), (1.0, &tr(&ax)), (-1.0, &bm), (-1.0, &tr(&bm)), (gamma, &x)]);
    assert!(!positive_definite(&neg(&y11), margin));
}
