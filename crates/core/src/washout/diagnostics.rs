//! Diagnostics of a washout design: what a user must see before trusting a controller.
//!
//! Closed-loop poles (computed from the actual interconnection (16), compared with the
//! predicted eig(A+BF) ∪ eig(A+LC)), the blocking-zero residual |K(1)| / |K(0)|, the
//! controller's own poles with the slowest one called out (a pole near z = 1 sits beside the
//! blocking zero and u washes out only over its time constant), the peak controller gain over
//! frequency, and the stability margins of the loop.
//!
//! Margins use the paper's positive feedback u = K y: the return difference is I − P K, so the
//! textbook loop transfer is L = −P K. Gain and phase margins are the SISO classical ones of
//! L; the modulus (disk-type) margin min_ω σ_min(I − P K) is valid for MIMO loops too.

use super::check;
use crate::error::Result;
use crate::linalg::{self, C64};
use crate::lti::{Domain, StateSpace};
use nalgebra::DMatrix;

/// Stability margins of the loop L = −P K.
#[derive(Debug, Clone, PartialEq)]
pub struct Margins {
    /// Smallest gain increase factor (> 1) that destabilizes, at a phase crossover; `None`
    /// when the phase never crosses −180° above unit gain (SISO only).
    pub gain_margin_upper: Option<f64>,
    /// Largest gain decrease factor (< 1) that destabilizes (for loops that need a minimum
    /// gain, e.g. around an unstable plant); `None` if none (SISO only).
    pub gain_margin_lower: Option<f64>,
    /// Phase margin in degrees at the gain crossover with the smallest margin (SISO only).
    pub phase_margin_deg: Option<f64>,
    /// Gain crossover frequency (rad/s) of that phase margin.
    pub crossover_freq: Option<f64>,
    /// min_ω σ_min(I − P K(e^{jω})): the distance of the Nyquist curve from −1 (modulus margin).
    pub modulus_margin: f64,
    /// Frequency (rad/s) of the modulus margin.
    pub modulus_margin_freq: f64,
}

/// The diagnostics attached to every design.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnostics {
    /// Eigenvalues of the closed-loop matrix A_c of (16), sorted.
    pub closed_loop_poles: Vec<C64>,
    /// ‖A_c‖_F: against the size of A + BF and A + LC, how non-normal the loop is (a loop
    /// matrix far larger than its poles has poles that rounding can move a long way).
    pub closed_loop_norm: f64,
    /// eig(A + BF) ∪ eig(A + LC), when the gains are known.
    pub predicted_poles: Option<Vec<C64>>,
    /// Largest distance between the two pole sets after matching (a forward error: for a
    /// pole shared by A + BF and A + LC the closed loop has a double, often defective,
    /// eigenvalue that no eigenvalue routine computes better than about √ε).
    pub pole_mismatch: Option<f64>,
    /// The backward error of the closed loop, when the gains are known: in the coordinates
    /// [x; w − x] the matrix A_c of (16) must be block upper triangular with diagonal blocks
    /// A + BF and A + LC (the proof of Theorem 1); this is the largest Frobenius norm of the
    /// (2,1) block and of the two diagonal blocks' deviations, relative to
    /// max(1, ‖A + BF‖_F, ‖A + LC‖_F) — not to ‖A_c‖, which a nearly ill-posed loop (D̂D ≈ I)
    /// inflates. Small means: the realized loop is within that relative perturbation of a loop
    /// with exactly the poles eig(A + BF) ∪ eig(A + LC), however sensitive those poles are.
    pub structure_residual: Option<f64>,
    /// The closed-loop poles against eig(A + BF) ∪ eig(A + LC) by clusters: predicted poles
    /// closer than [`CLUSTER_TOL`] (relative) form one cluster, and the mean of the closed-loop
    /// poles matched to a cluster is compared with the cluster's mean (the mean of a cluster
    /// of eigenvalues is well conditioned even where its members are not). Largest difference
    /// relative to max(1, |pole|).
    pub pole_cluster_mismatch: Option<f64>,
    /// Is the closed loop asymptotically stable?
    pub closed_loop_stable: bool,
    /// ‖K(1)‖₂ (‖K(0)‖₂ in continuous time).
    pub blocking_residual: f64,
    /// The same relative to the size of the terms that cancel (see [`super::WashoutCheck`]).
    pub blocking_residual_rel: f64,
    /// Controller poles (eig Â), sorted.
    pub controller_poles: Vec<C64>,
    /// The controller pole nearest the steady-state point (z = 1 / s = 0).
    pub slowest_controller_pole: Option<C64>,
    /// Its distance |1 − p| (|p| in continuous time).
    pub slowest_distance: f64,
    /// Time scale (s) of that near pole–zero pair: dt / |1 − p| (1/|p| in continuous time).
    pub slowest_time_constant: f64,
    /// Largest σ_max(K) over frequency and where (rad/s).
    pub peak_gain: f64,
    pub peak_gain_freq: f64,
    pub margins: Margins,
}

/// Frequency grid (rad/s) for a loop: logarithmic, up to Nyquist in discrete time, spanning
/// the pole magnitudes in continuous time.
pub fn frequency_grid(systems: &[&StateSpace], points: usize) -> Vec<f64> {
    let dom = systems[0].domain();
    let (lo, hi) = match dom {
        Domain::Discrete(dt) => (1e-4 / dt, std::f64::consts::PI / dt),
        Domain::Continuous => {
            let mags: Vec<f64> = systems
                .iter()
                .flat_map(|s| s.poles().unwrap_or_default())
                .map(|p| p.norm())
                .filter(|&m| m > 0.0)
                .collect();
            let mn = mags.iter().copied().fold(f64::INFINITY, f64::min);
            let mx = mags.iter().copied().fold(0.0, f64::max);
            if mags.is_empty() {
                (1e-3, 1e3)
            } else {
                (mn * 1e-3, mx * 1e3)
            }
        }
    };
    let (l0, l1) = (lo.ln(), hi.ln());
    (0..points)
        .map(|i| (l0 + (l1 - l0) * i as f64 / (points - 1) as f64).exp())
        .collect()
}

/// The closed-loop poles the gains place, eig(A + BF) ∪ eig(A + LC), with `zeros` more poles
/// at 0 (the FIR states of [`super::double`]), sorted.
pub(crate) fn placed_poles(plant: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>, zeros: usize) -> Result<Vec<C64>> {
    let (n, r, m) = (plant.nstates(), plant.ninputs(), plant.noutputs());
    if f.shape() != (r, n) || l.shape() != (n, m) {
        return Err(crate::Error::Dimension(format!(
            "F is {}x{} and L {}x{}, the plant needs {r}x{n} and {n}x{m}",
            f.nrows(),
            f.ncols(),
            l.nrows(),
            l.ncols()
        )));
    }
    let mut p = linalg::eigvals(&(plant.a() + plant.b() * f))?;
    p.extend(linalg::eigvals(&(plant.a() + l * plant.c()))?);
    p.extend(std::iter::repeat_n(C64::new(0.0, 0.0), zeros));
    linalg::sort_poles(&mut p);
    Ok(p)
}

/// Computes the [`Diagnostics`] of plant + controller; `gains` = (F, L) when known.
pub fn diagnose(
    plant: &StateSpace,
    k: &StateSpace,
    gains: Option<(&DMatrix<f64>, &DMatrix<f64>)>,
) -> Result<Diagnostics> {
    let predicted_poles = gains.map(|(f, l)| placed_poles(plant, f, l, 0)).transpose()?;
    let structure = gains.map(|(f, l)| move |ac: &DMatrix<f64>| structure_residual(plant, ac, f, l));
    diagnose_predicted(
        plant,
        k,
        predicted_poles,
        structure.as_ref().map(|s| s as StructureResidual<'_>),
    )
}

/// The block-structure residual of a loop, from its matrix A_c ([`Diagnostics::structure_residual`]).
pub type StructureResidual<'a> = &'a dyn Fn(&DMatrix<f64>) -> f64;

/// [`diagnose`] for a controller whose loop has other predicted poles than eig(A + BF) ∪
/// eig(A + LC) (e.g. the double-zero controller of [`super::double`], whose loop also has
/// the FIR's poles at 0), given as `predicted`; no block-structure residual is computed
/// unless `structure` gives it from the loop matrix A_c.
pub fn diagnose_predicted(
    plant: &StateSpace,
    k: &StateSpace,
    predicted: Option<Vec<C64>>,
    structure: Option<StructureResidual<'_>>,
) -> Result<Diagnostics> {
    let predicted_poles = predicted;
    let dom = plant.domain();
    let cl = plant.closed_loop_with(k)?;
    let closed_loop_poles = cl.poles()?;
    let closed_loop_stable = closed_loop_poles.iter().all(|&p| dom.is_stable_pole(p));
    let pole_mismatch = predicted_poles
        .as_ref()
        .map(|p| linalg::pole_distance(p, &closed_loop_poles));
    let structure_residual = structure.map(|s| s(cl.a()));
    let pole_cluster_mismatch = predicted_poles
        .as_ref()
        .map(|p| cluster_mismatch(p, &closed_loop_poles));
    let wc = check(k)?;
    let controller_poles = k.poles()?;
    let ss = dom.steady_state_point();
    let slowest = controller_poles
        .iter()
        .copied()
        .min_by(|a, b| (a - ss).norm().total_cmp(&(b - ss).norm()));
    let slowest_distance = slowest.map(|p| (p - ss).norm()).unwrap_or(f64::INFINITY);
    let slowest_time_constant = match dom {
        Domain::Discrete(dt) => dt / slowest_distance,
        Domain::Continuous => 1.0 / slowest_distance,
    };
    let grid = frequency_grid(&[plant, k], 2000);
    let mut peak = (0.0f64, 0.0f64);
    let mut resp = Vec::with_capacity(grid.len());
    let (pg, kg) = (plant.freqresp_grid(&grid)?, k.freqresp_grid(&grid)?);
    for ((&w, pw), kw) in grid.iter().zip(pg).zip(kg) {
        let (Ok(pw), Ok(kw)) = (pw, kw) else {
            continue;
        };
        let Some(ks) = linalg::singular_values_c(&kw) else {
            continue;
        };
        let kmax = ks.first().copied().unwrap_or(0.0);
        if kmax > peak.0 {
            peak = (kmax, w);
        }
        resp.push((w, pw, kw));
    }
    let margins = margins(&resp, matches!(dom, Domain::Discrete(_)));
    Ok(Diagnostics {
        closed_loop_norm: cl.a().norm(),
        closed_loop_poles,
        predicted_poles,
        pole_mismatch,
        structure_residual,
        pole_cluster_mismatch,
        closed_loop_stable,
        blocking_residual: wc.residual,
        blocking_residual_rel: wc.relative_residual,
        controller_poles,
        slowest_controller_pole: slowest,
        slowest_distance,
        slowest_time_constant,
        peak_gain: peak.0,
        peak_gain_freq: peak.1,
        margins,
    })
}

/// Predicted poles closer than this (relative to max(1, |pole|)) are one cluster in
/// [`Diagnostics::pole_cluster_mismatch`].
pub const CLUSTER_TOL: f64 = 1e-4;

/// See [`Diagnostics::pole_cluster_mismatch`].
fn cluster_mismatch(predicted: &[C64], computed: &[C64]) -> f64 {
    if predicted.len() != computed.len() {
        return f64::INFINITY;
    }
    // Connected components of "closer than CLUSTER_TOL".
    let near = |a: C64, b: C64| (a - b).norm() <= CLUSTER_TOL * a.norm().max(b.norm()).max(1.0);
    let mut label: Vec<usize> = (0..predicted.len()).collect();
    for i in 0..predicted.len() {
        for j in 0..i {
            if near(predicted[i], predicted[j]) {
                let (old, new) = (label[i].max(label[j]), label[i].min(label[j]));
                label.iter_mut().filter(|l| **l == old).for_each(|l| *l = new);
            }
        }
    }
    let mut used = vec![false; computed.len()];
    let mut worst = 0.0f64;
    let mut clusters: Vec<usize> = label.clone();
    clusters.sort_unstable();
    clusters.dedup();
    for c in clusters {
        let members: Vec<C64> = (0..predicted.len())
            .filter(|&i| label[i] == c)
            .map(|i| predicted[i])
            .collect();
        let k = members.len() as f64;
        let center = members.iter().sum::<C64>() / k;
        let mut picked = C64::new(0.0, 0.0);
        for _ in 0..members.len() {
            let j = (0..computed.len())
                .filter(|&j| !used[j])
                .min_by(|&a, &b| (computed[a] - center).norm().total_cmp(&(computed[b] - center).norm()));
            let Some(j) = j else { return f64::INFINITY };
            used[j] = true;
            picked += computed[j];
        }
        worst = worst.max((picked / k - center).norm() / center.norm().max(1.0));
    }
    worst
}

/// See [`Diagnostics::structure_residual`]; `ac` is A_c of (16) in the state order [x; w].
fn structure_residual(plant: &StateSpace, ac: &DMatrix<f64>, f: &DMatrix<f64>, l: &DMatrix<f64>) -> f64 {
    let n = plant.nstates();
    if ac.nrows() != 2 * n {
        return f64::INFINITY;
    }
    // With T = [I 0; I I]: T⁻¹ A_c T = [A11 + A12, A12; A21 + A22 − A11 − A12, A22 − A12].
    let blk = |i: usize, j: usize| ac.view((i * n, j * n), (n, n)).into_owned();
    let (a11, a12, a21, a22) = (blk(0, 0), blk(0, 1), blk(1, 0), blk(1, 1));
    let (abf, alc) = (plant.a() + plant.b() * f, plant.a() + l * plant.c());
    let e11 = (&a11 + &a12 - &abf).norm();
    let e21 = (&a21 + &a22 - &a11 - &a12).norm();
    let e22 = (&a22 - &a12 - &alc).norm();
    e11.max(e21).max(e22) / abf.norm().max(alc.norm()).max(1.0)
}

/// Margins from sampled responses (ω, P(ω), K(ω)); crossings are located by linear
/// interpolation between grid points (2000 log-spaced points). In discrete time the last
/// point is the Nyquist frequency, where L(−1) is real: a negative value there is a phase
/// crossover even though Im L does not change sign (it is only rounding noise).
fn margins(resp: &[(f64, DMatrix<C64>, DMatrix<C64>)], ends_at_nyquist: bool) -> Margins {
    let mut mm = (f64::INFINITY, 0.0);
    let mut siso = true;
    let mut loop_vals: Vec<(f64, C64)> = Vec::with_capacity(resp.len());
    for (w, p, k) in resp {
        let pk = p * k;
        let m = pk.nrows();
        let rd = DMatrix::<C64>::identity(m, m) - &pk;
        let Some(smin) = linalg::singular_values_c(&rd).and_then(|s| s.last().copied()) else {
            continue;
        };
        if smin < mm.0 {
            mm = (smin, *w);
        }
        if pk.shape() == (1, 1) {
            loop_vals.push((*w, -pk[(0, 0)]));
        } else {
            siso = false;
        }
    }
    let (mut gm_up, mut gm_lo, mut pm, mut wc) = (None::<f64>, None::<f64>, None::<f64>, None::<f64>);
    // A phase crossover where L = −1/g: g > 1 bounds the gain increase, g < 1 the decrease.
    let mut crossing = |re: f64| {
        if re < 0.0 {
            let g = 1.0 / (-re);
            if g > 1.0 {
                gm_up = Some(gm_up.map_or(g, |v: f64| v.min(g)));
            } else {
                gm_lo = Some(gm_lo.map_or(g, |v: f64| v.max(g)));
            }
        }
    };
    if siso {
        for win in loop_vals.windows(2) {
            let ((w0, l0), (w1, l1)) = (win[0], win[1]);
            // Phase crossover: L crosses the negative real axis (Im changes sign with Re < 0).
            if l0.im.signum() != l1.im.signum() && l0.im != l1.im {
                let t = l0.im / (l0.im - l1.im);
                crossing(l0.re + t * (l1.re - l0.re));
            }
            // Gain crossover: |L| crosses 1.
            let (a0, a1) = (l0.norm() - 1.0, l1.norm() - 1.0);
            if a0.signum() != a1.signum() && a0 != a1 {
                let t = a0 / (a0 - a1);
                let ph0 = l0.arg();
                let mut dph = l1.arg() - ph0;
                if dph > std::f64::consts::PI {
                    dph -= 2.0 * std::f64::consts::PI;
                } else if dph < -std::f64::consts::PI {
                    dph += 2.0 * std::f64::consts::PI;
                }
                let ph = ph0 + t * dph;
                // Phase margin: distance of the phase from −180°, in (−180°, 180°].
                let mut margin = ph.to_degrees() + 180.0;
                while margin > 180.0 {
                    margin -= 360.0;
                }
                while margin <= -180.0 {
                    margin += 360.0;
                }
                if pm.is_none_or(|v| margin.abs() < v.abs()) {
                    pm = Some(margin);
                    wc = Some(w0 + t * (w1 - w0));
                }
            }
        }
    }
    if siso && ends_at_nyquist {
        if let Some(&(_, l)) = loop_vals.last() {
            crossing(l.re);
        }
    }
    Margins {
        gain_margin_upper: gm_up,
        gain_margin_lower: gm_lo,
        phase_margin_deg: pm,
        crossover_freq: wc,
        modulus_margin: mm.0,
        modulus_margin_freq: mm.1,
    }
}
