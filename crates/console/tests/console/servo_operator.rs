//! Identify and redesign on the human + position-servo path, with a synthetic person at the
//! mouse: a delayed feedback law on what a person sees (cart position, pendulum tilt and their
//! rates), a little seeded motor noise, and a weak lean toward the rail centre.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::VecDeque;
use washout_console::metrics::{Condition, ConditionSummary};
use washout_console::session::Sample;
use washout_console::{Session, SessionConfig};

/// The synthetic person's law, in rail coordinates (the mouse is cos α times the command):
///
/// x_cmd = x̂ + lead·dx̂/dt + kp·(φ̂ + lean·x̂) + kd·dφ̂/dt + remnant,
///
/// where x̂ and φ̂ = θ − α are seen `delay` samples late (and acted on one sample later still,
/// when the session reads the mouse) and the rates are finite differences of what is seen.
/// Moving the command toward the side the pendulum leans (kp, kd) balances it; the lead on the
/// cart's motion makes up for the servo's damping and the perception delay; the tilt target
/// φ* = −lean·x brings the cart back to the centre (a pendulum is steered by leaning it first).
#[derive(Debug, Clone, Copy)]
struct Person {
    /// Perception delay (samples of 20 ms).
    delay: usize,
    /// Command per radian of tilt (m/rad).
    kp: f64,
    /// Command per rad/s of tilt rate (m s/rad).
    kd: f64,
    /// Lead on the cart's velocity (s).
    lead: f64,
    /// Tilt toward the centre per metre off it (rad/m).
    lean: f64,
    /// Std of the white motor remnant on the command, per sample (m).
    remnant: f64,
}

/// Chosen on the linearized loop (servo ZOH at 20 ms, the delay line, the finite differences):
/// stable for perception delays of 5 to 11 samples, and at 8 samples (0.18 s with the read-out
/// sample) it has a 0.8 Hz mode with ζ ≈ 0.25 and a 4.7 Hz one with ζ ≈ 0.12: the lightly
/// damped quivering of manual control that the support is for. A command relative to the seen
/// cart position (kp·φ alone) does not balance: the servo's 2ζω damping turns it into a
/// velocity command; the lead of 0.4 s ≈ 2ζ/ω + the delay undoes that.
const PERSON: Person = Person {
    delay: 8,
    kp: 1.0,
    kd: 0.25,
    lead: 0.4,
    lean: 0.1,
    remnant: 0.002,
};

struct SyntheticPerson {
    p: Person,
    seen: VecDeque<(f64, f64)>,
    last: Option<(f64, f64)>,
    rng: ChaCha8Rng,
}

impl SyntheticPerson {
    fn new(p: Person, seed: u64) -> Self {
        SyntheticPerson {
            p,
            seen: VecDeque::with_capacity(p.delay + 1),
            last: None,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Looks at a sample; returns the mouse position (horizontal m) for the next one.
    fn look(&mut self, x: &Sample, h: f64) -> f64 {
        self.seen.push_back((x.x, x.theta - x.alpha));
        let (xs, phi) = if self.seen.len() > self.p.delay {
            self.seen.pop_front().unwrap()
        } else {
            self.seen[0]
        };
        let (xd, phid) = self.last.map_or((0.0, 0.0), |(x0, p0)| ((xs - x0) / h, (phi - p0) / h));
        self.last = Some((xs, phi));
        let e: f64 = StandardNormal.sample(&mut self.rng);
        let p = &self.p;
        let cmd = xs + p.lead * xd + p.kp * (phi + p.lean * xs) + p.kd * phid + p.remnant * e;
        cmd * x.alpha.cos()
    }
}

/// Runs `seconds` with the person at the mouse; the pendulum must not fall. Returns the samples.
fn balance(s: &mut Session, person: &mut SyntheticPerson, seconds: f64, what: &str) -> Vec<Sample> {
    let h = s.config().h;
    let mut out = Vec::new();
    for _ in 0..(seconds / h).round() as usize {
        let x = s
            .step()
            .unwrap_or_else(|| panic!("{what}: no sample (fallen: {:?}, waiting: {})", s.fallen(), s.waiting()));
        assert!(!x.fell, "{what}: {:?}", s.fallen());
        let m = person.look(&x, h);
        s.set_mouse(m);
        out.push(x);
    }
    out
}

fn condition(sum: &[ConditionSummary], c: Condition) -> ConditionSummary {
    sum.iter()
        .find(|x| x.condition == c.name())
        .unwrap_or_else(|| panic!("no {} in {sum:?}", c.name()))
        .clone()
}

/// RMS(θ − α) and std(v) of samples.
fn moments(xs: &[Sample]) -> (f64, f64) {
    let n = xs.len() as f64;
    let rms = (xs.iter().map(|x| (x.theta - x.alpha).powi(2)).sum::<f64>() / n).sqrt();
    let mean_v = xs.iter().map(|x| x.v).sum::<f64>() / n;
    let std_v = (xs.iter().map(|x| (x.v - mean_v).powi(2)).sum::<f64>() / n).sqrt();
    (rms, std_v)
}

#[test]
fn a_synthetic_person_on_the_servo_gets_a_washout_controller_that_reduces_vibration() {
    let _serial = crate::SERIAL.blocking_lock();
    let started = std::time::Instant::now();
    for seed in 0..3u64 {
        let mut s = Session::new(
            SessionConfig {
                seed,
                ..Default::default()
            },
            Vec::new(),
        );
        assert!(s.controller().is_none(), "the servo starts without a controller");
        let mut person = SyntheticPerson::new(PERSON, 1000 + seed);
        let warm = (2.0 / s.config().h).round() as usize;
        // The trial starts when the mouse reaches the cart.
        s.set_mouse(0.0);
        let mut clean = balance(&mut s, &mut person, 30.0, "manual").split_off(warm);
        s.set_recording(true);
        balance(&mut s, &mut person, 40.0, "recording");
        // "manual" of the session metrics: the 30 s and the recording, with its excitation.
        let man = condition(&s.metrics().summary(), Condition::Manual);
        let job = s.redesign_job().expect("40 s recorded");
        assert!((job.seconds() - 39.0).abs() < 1e-9, "{}", job.seconds());
        let info = match s.apply_redesign(job.run()) {
            Ok(info) => info,
            Err(why) => panic!("seed {seed}: the redesign was refused: {why}"),
        };
        s.set_recording(false);
        println!(
            "seed {seed}: {} | |K(1)| {:.1e} | modulus margin {:.3} | peak |K| {:.4} m/rad | notes {:?}\n  \
             model poles {:.4?}\n  controller poles {:.4?}",
            info.label,
            info.k1_residual,
            info.modulus_margin.unwrap_or(f64::NAN),
            info.peak_gain.unwrap_or(f64::NAN),
            info.notes,
            info.model_poles,
            info.poles
        );
        assert_eq!(info.id, 1);
        assert!(info.k1_residual < 1e-8, "seed {seed}: |K(1)| = {:e}", info.k1_residual);
        // The excitation adds to the vibration while recording, so manual control is also
        // measured without it: 60 s with the controller present and the support off.
        let after = balance(&mut s, &mut person, 60.0, "manual after the redesign");
        assert!(
            after.iter().all(|x| x.u == 0.0 && x.gain == 0.0),
            "seed {seed}: support off means u = 0"
        );
        clean.extend_from_slice(&after[warm..]);
        let (clean_rms, clean_std_v) = moments(&clean);
        s.set_support(true).expect("a controller exists now");
        balance(&mut s, &mut person, 60.0, "supported");
        assert!(
            s.support_requested(),
            "seed {seed}: the supervisor faded the support out"
        );
        let sup = condition(&s.metrics().summary(), Condition::Supported(1));
        let (ratio, ratio_clean) = (sup.rms_theta / man.rms_theta, sup.rms_theta / clean_rms);
        println!(
            "seed {seed}: manual (with recording) {:.0} s RMS(θ−α) {:.5} rad std v {:.5} m mean u {:.1e} m\n  \
             manual without excitation {:.0} s RMS {:.5} rad std v {:.5} m\n  \
             support #1 {:.0} s RMS {:.5} rad std v {:.5} m mean u {:.1e} m\n  \
             ratios: RMS {:.3} to manual, {:.3} to manual without excitation; std v {:.3}",
            man.seconds,
            man.rms_theta,
            man.std_v,
            man.mean_u,
            clean.len() as f64 * s.config().h,
            clean_rms,
            clean_std_v,
            sup.seconds,
            sup.rms_theta,
            sup.std_v,
            sup.mean_u,
            ratio,
            ratio_clean,
            sup.std_v / clean_std_v
        );
        // 60 s less the 1 s fade and the 2 s warm-up of the segment.
        assert!((sup.seconds - 57.0).abs() < 0.1, "seed {seed}: {sup:?}");
        // The observer weight scales with the recorded variance of θ: for this calm person
        // (RMS 0.002 rad, a tenth of the reference operator's) the support still acts.
        assert!(
            ratio_clean < 0.95 && ratio < 0.95,
            "seed {seed}: the support did not reduce the vibration: RMS {:.5} vs {clean_rms:.5} without excitation, \
             {:.5} with",
            sup.rms_theta,
            man.rms_theta
        );
        // θ sits at α = 0.18 rad, so a support with K(1) of the order of its peak gain would
        // shift u by millimetres; washout keeps it at the numerical noise.
        assert!(
            sup.mean_u.abs() < 0.01 * sup.std_v,
            "seed {seed}: the support biases the cart: mean u {:e} m",
            sup.mean_u
        );
    }
    println!("runtime {:.2} s", started.elapsed().as_secs_f64());
}

/// A noisier person (20 mm remnant, RMS(θ − α) ≈ 0.02 rad like the reference operator), person
/// seed 1002: after 30 s of manual control and 40 s recorded, the session and the person.
fn noisy_person_recorded(cross_check: bool) -> (Session, SyntheticPerson) {
    let mut cfg = SessionConfig {
        seed: 2,
        ..Default::default()
    };
    cfg.redesign.cross_check = cross_check;
    let mut s = Session::new(cfg, Vec::new());
    let mut person = SyntheticPerson::new(
        Person {
            remnant: 0.02,
            ..PERSON
        },
        1002,
    );
    s.set_mouse(0.0);
    balance(&mut s, &mut person, 30.0, "manual");
    s.set_recording(true);
    balance(&mut s, &mut person, 40.0, "recording");
    s.set_recording(false);
    (s, person)
}

/// Runs up to `seconds` with support on; returns when the support was faded out (s), if it was.
fn supported_until_faded(s: &mut Session, person: &mut SyntheticPerson, seconds: f64) -> Option<f64> {
    s.set_support(true).unwrap();
    let h = s.config().h;
    for k in 0..(seconds / h) as usize {
        let x = s.step()?;
        let m = person.look(&x, h);
        s.set_mouse(m);
        if !s.support_requested() {
            return Some(k as f64 * h);
        }
    }
    None
}

/// For this person the modal design passes every check on the model identified from the whole
/// recording (modulus margin ≥ 0.3 and more) and still makes the real loop worse. Two defences:
/// the cross-check on the models of each half of the recording rejects it before it is applied,
/// and, were it applied anyway, the performance supervisor fades it out.
#[test]
fn a_design_that_would_hurt_the_real_loop_is_rejected_by_the_cross_check_or_faded_out() {
    let _serial = crate::SERIAL.blocking_lock();
    // Without the cross-check: applied, then caught by the performance supervisor.
    let (mut s, mut person) = noisy_person_recorded(false);
    let job = s.redesign_job().expect("40 s recorded");
    let info = s
        .apply_redesign(job.run())
        .expect("the checks on the whole-data model pass");
    assert!(info.modulus_margin.unwrap() >= 0.3);
    s.take_notices();
    let t = supported_until_faded(&mut s, &mut person, 60.0);
    let notices = format!("{:?}", s.take_notices());
    let t = t.unwrap_or_else(|| panic!("support stayed on: {notices}"));
    assert!(notices.contains("performance supervisor"), "{notices}");
    // Within the window after the support reached full gain (1 s fade + 10 s window).
    assert!(t < 25.0, "faded out after {t} s");
    println!("without the cross-check: faded out {t:.1} s after support on: {notices}");

    // With it (the default): the same data give no harmful controller.
    let (mut s, mut person) = noisy_person_recorded(true);
    let job = s.redesign_job().expect("40 s recorded");
    match s.apply_redesign(job.run()) {
        Err(why) => {
            println!("with the cross-check: refused: {why}");
            assert!(why.contains("half of the recording"), "{why}");
            assert!(s.controller().is_none());
        }
        Ok(info) => {
            println!("with the cross-check: applied {} ({:?})", info.label, info.notes);
            assert!(
                info.notes.iter().any(|n| n.contains("half of the recording")),
                "{:?}",
                info.notes
            );
            let t = supported_until_faded(&mut s, &mut person, 60.0);
            assert!(
                t.is_none(),
                "the weaker design was faded out too: {:?}",
                s.take_notices()
            );
        }
    }
}
