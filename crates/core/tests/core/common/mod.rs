//! Seeded random plants and pole sets shared by the integration tests.
#![allow(dead_code)]

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use washout_core::{Domain, StateSpace, C64};

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Standard normal by Box–Muller (keeps the dev-dependencies to rand + rand_chacha).
pub fn normal(r: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = r.random::<f64>().max(1e-300);
    let u2: f64 = r.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

pub fn randn(r: &mut ChaCha8Rng, rows: usize, cols: usize) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |_, _| normal(r))
}

/// A random plant (n states, r inputs, m outputs) in `domain`, optionally with a direct term.
/// Discrete plants have spectral radius around 1 (some unstable modes); continuous ones have
/// eigenvalues of both signs. The existence condition of Theorems 1/2 is not enforced here.
pub fn plant(r: &mut ChaCha8Rng, n: usize, ni: usize, no: usize, domain: Domain, with_d: bool) -> StateSpace {
    let scale = 1.0 / (n as f64).sqrt();
    let a = match domain {
        Domain::Discrete(_) => randn(r, n, n) * (1.05 * scale),
        Domain::Continuous => randn(r, n, n) * (2.0 * scale),
    };
    let b = randn(r, n, ni);
    let c = randn(r, no, n);
    // The direct term shrinks with n: with the large gains of high-order placements, a D of
    // order one puts (F, L) next to the boundary of S (I + Q'D, R = I − A + LDF nearly
    // singular), where designs are refused rather than tested.
    let d = if with_d {
        randn(r, no, ni) * (0.3 / n.max(1) as f64)
    } else {
        DMatrix::zeros(no, ni)
    };
    StateSpace::new(a, b, c, d, domain).unwrap()
}

/// n random stable poles closed under conjugation, roughly half of them in complex pairs,
/// kept away from each other and from the stability boundary.
pub fn stable_poles(r: &mut ChaCha8Rng, n: usize, domain: Domain) -> Vec<C64> {
    let mut p = Vec::with_capacity(n);
    while p.len() < n {
        let complex = n - p.len() >= 2 && r.random::<f64>() < 0.5;
        let z = match domain {
            Domain::Discrete(_) => {
                let rad = 0.2 + 0.7 * r.random::<f64>();
                let ang = if complex { 0.2 + 2.5 * r.random::<f64>() } else { 0.0 };
                C64::from_polar(rad, ang)
            }
            Domain::Continuous => C64::new(
                -0.5 - 4.0 * r.random::<f64>(),
                if complex { 0.3 + 4.0 * r.random::<f64>() } else { 0.0 },
            ),
        };
        if p.iter().any(|q: &C64| (q - z).norm() < 0.02) {
            continue;
        }
        p.push(z);
        if complex {
            p.push(z.conj());
        }
    }
    p
}

/// Relative Frobenius distance ‖x − y‖ / max(‖y‖, 1e-300).
pub fn rel(x: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
    (x - y).norm() / y.norm().max(1e-300)
}

/// The stacked controller matrix [Â B̂; Ĉ D̂].
pub fn stacked(k: &StateSpace) -> DMatrix<f64> {
    let (n, m, r) = (k.nstates(), k.ninputs(), k.noutputs());
    let mut s = DMatrix::zeros(n + r, n + m);
    s.view_mut((0, 0), (n, n)).copy_from(k.a());
    s.view_mut((0, n), (n, m)).copy_from(k.b());
    s.view_mut((n, 0), (r, n)).copy_from(k.c());
    s.view_mut((n, n), (r, m)).copy_from(k.d());
    s
}

/// A matrix stored as a JSON array of rows (the fixtures' format).
pub fn json_matrix(v: &serde_json::Value) -> DMatrix<f64> {
    let rows = v.as_array().expect("matrix: array of rows");
    let cols = rows.first().map_or(0, |r| r.as_array().expect("row").len());
    let data: Vec<f64> = rows
        .iter()
        .flat_map(|r| r.as_array().expect("row").iter().map(|x| x.as_f64().expect("number")))
        .collect();
    DMatrix::from_row_slice(rows.len(), cols, &data)
}

/// Largest distance between two pole sets after greedy nearest matching, each distance
/// relative to max(1, |p|).
pub fn pole_set_distance(ours: &[C64], theirs: &[C64]) -> f64 {
    assert_eq!(ours.len(), theirs.len(), "pole counts differ: {ours:?} vs {theirs:?}");
    let mut used = vec![false; theirs.len()];
    let mut worst = 0.0f64;
    for p in ours {
        let (j, d) = theirs
            .iter()
            .enumerate()
            .filter(|(j, _)| !used[*j])
            .map(|(j, q)| (j, (p - q).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        used[j] = true;
        worst = worst.max(d / p.norm().max(1.0));
    }
    worst
}

/// A complex vector {"re": [..], "im": [..]} of a fixture.
pub fn json_cvec(v: &serde_json::Value) -> Vec<C64> {
    let re = v["re"].as_array().expect("re");
    let im = v["im"].as_array().expect("im");
    re.iter()
        .zip(im)
        .map(|(a, b)| C64::new(a.as_f64().unwrap(), b.as_f64().unwrap()))
        .collect()
}

/// Exponents k₁…kₙ evenly spread over [−k, k] (both ends present), in a random order: the
/// state scaling T = diag(10^kᵢ) of the balancing invariance tests.
pub fn spread_exponents(rng: &mut ChaCha8Rng, n: usize, k: f64) -> Vec<f64> {
    let mut e: Vec<f64> = (0..n)
        .map(|i| {
            if n == 1 {
                k
            } else {
                -k + 2.0 * k * i as f64 / (n - 1) as f64
            }
        })
        .collect();
    for i in (1..n).rev() {
        e.swap(i, rng.random_range(0..=i));
    }
    e
}
