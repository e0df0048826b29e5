//! The console session without clocks or sockets: Section IV.B with the simulated operator,
//! stepped as fast as it computes.

use std::sync::Arc;
use washout_console::metrics::Condition;
use washout_console::redesign::RedesignOutcome;
use washout_console::{bootstrap_force_controller, Driver, RedesignConfig, Session, SessionConfig};

fn steps(s: &mut Session, seconds: f64) {
    for _ in 0..(seconds / s.config().h).round() as usize {
        assert!(s.step().is_some(), "the trial ended: {:?}", s.fallen());
    }
}

fn simulated(seed: u64) -> Session {
    let cfg = SessionConfig {
        driver: Driver::Simulated,
        seed,
        ..Default::default()
    };
    let boot = bootstrap_force_controller(seed, &RedesignConfig::default()).expect("bootstrap design");
    Session::new(cfg, vec![Arc::new(boot)])
}

#[test]
fn identify_and_redesign_with_the_simulated_operator_reduces_vibration_without_bias() {
    let _serial = crate::SERIAL.blocking_lock();
    let mut h2_applied = 0;
    for seed in 0..4u64 {
        let mut s = simulated(seed);
        steps(&mut s, 40.0);
        s.set_support(true).unwrap();
        s.set_recording(true);
        steps(&mut s, 40.0);
        let job = s.redesign_job().expect("enough data");
        let out = job.run();
        let info = match s.apply_redesign(out) {
            Ok(i) => i,
            Err(why) => panic!("seed {seed}: redesign refused: {why}"),
        };
        assert_eq!(info.id, 2);
        // On closed-loop data the H2 design is tried; the notes say which design was applied
        // and give both J.
        let choice = info
            .notes
            .iter()
            .find(|n| n.starts_with("redesign: H2 design applied") || n.starts_with("redesign: the modal design kept"))
            .unwrap_or_else(|| panic!("seed {seed}: no design choice in {:?}", info.notes));
        if choice.starts_with("redesign: H2 design applied") {
            assert!(choice.contains("the modal design's J"), "{choice}");
            h2_applied += 1;
        }
        s.set_recording(false);
        steps(&mut s, 60.0);
        assert!(
            s.support_requested(),
            "seed {seed}: no supervisor faded the support: {:?}",
            s.take_notices()
        );
        let sum = s.metrics().summary();
        let get = |c: Condition| sum.iter().find(|x| x.condition == c.name()).unwrap().clone();
        let (man, tuned) = (get(Condition::Manual), get(Condition::Supported(2)));
        println!(
            "seed {seed}: manual RMS {:.4} std v {:.4}; tuned RMS {:.4} ({:.2}) std v {:.4} ({:.2}) mean u {:.2e}",
            man.rms_theta,
            man.std_v,
            tuned.rms_theta,
            tuned.rms_theta_ratio.unwrap(),
            tuned.std_v,
            tuned.std_v_ratio.unwrap(),
            tuned.mean_u
        );
        assert!(tuned.rms_theta_ratio.unwrap() < 0.9, "seed {seed}: {tuned:?}");
        assert!(tuned.mean_u.abs() < 0.01, "seed {seed}: {tuned:?}");
        assert!(info.k1_residual < 1e-8);
    }
    assert!(h2_applied >= 1, "the H2 design was never applied");
}

fn human(actuator: washout_console::ActuatorKind) -> Session {
    Session::new(
        SessionConfig {
            actuator,
            ..Default::default()
        },
        Vec::new(),
    )
}

#[test]
fn without_a_controller_support_is_refused_and_redesign_explains_what_is_missing() {
    let _serial = crate::SERIAL.blocking_lock();
    let mut s = human(washout_console::ActuatorKind::Servo);
    let why = s.set_support(true).unwrap_err();
    assert!(why.contains("record"), "{why}");
    assert!(!s.support_requested());
    let why = s.redesign_job().unwrap_err();
    assert!(why.contains("nothing recorded"), "{why}");
    s.set_recording(true);
    assert!(
        s.waiting() && s.step().is_none(),
        "a person's trial waits for the mouse"
    );
    s.set_mouse(0.3);
    assert!(s.waiting(), "a mouse far from the cart does not start it");
    s.set_mouse(0.01);
    for _ in 0..250 {
        s.step();
    }
    let why = s.redesign_job().unwrap_err();
    assert!(why.contains("at least 20 s"), "{why}");
    assert!(!s.redesign_running());
}

#[test]
fn the_servo_cart_follows_the_mouse_and_an_unbalanced_pendulum_falls_until_reset() {
    let _serial = crate::SERIAL.blocking_lock();
    let mut s = human(washout_console::ActuatorKind::Servo);
    s.set_mouse(0.0);
    s.set_mouse(0.3);
    let mut last = None;
    while let Some(x) = s.step() {
        last = Some(x);
    }
    let last = last.unwrap();
    assert!(last.fell && s.fallen().is_some());
    // The command is the mouse projected on the rail: x_cmd = 0.3 / cos α.
    assert!((last.v - 0.3 / s.alpha().cos()).abs() < 1e-12);
    assert!(last.x > 0.0, "the cart moved toward the mouse: {last:?}");
    assert!(s.step().is_none(), "nothing is simulated after a fall");
    let trial = s.trial();
    s.reset();
    assert_eq!(s.trial(), trial + 1);
    assert!(s.step().is_none(), "the new trial waits for the mouse at the cart");
    s.set_mouse(0.02);
    let first = s.step().unwrap();
    assert!((first.theta - s.alpha() - 0.01).abs() < 1e-12 && first.x == 0.0);
}

#[test]
fn a_random_incline_is_hidden_and_in_range_and_the_simulated_operator_needs_the_force_actuator() {
    let _serial = crate::SERIAL.blocking_lock();
    let mut s = human(washout_console::ActuatorKind::Servo);
    s.set_alpha(None).unwrap();
    assert!(s.alpha_hidden());
    let (lo, hi) = s.config().random_alpha;
    assert!((lo..=hi).contains(&s.alpha()));
    assert!(s.set_alpha(Some(0.9)).is_err());
    s.set_alpha(Some(0.1)).unwrap();
    assert!(!s.alpha_hidden() && s.alpha() == 0.1);
    s.set_driver(Driver::Simulated);
    assert_eq!(s.actuator(), washout_console::ActuatorKind::Force);
    assert!(s.set_actuator(washout_console::ActuatorKind::Servo).is_err());
    // The simulated operator balances on its own.
    for _ in 0..1500 {
        assert!(s.step().is_some(), "{:?}", s.fallen());
    }
}

#[test]
fn recordings_are_split_at_resets_and_a_design_for_another_actuator_is_not_applied() {
    let _serial = crate::SERIAL.blocking_lock();
    let mut s = simulated(7);
    s.set_recording(true);
    steps(&mut s, 12.0);
    s.reset();
    steps(&mut s, 12.0);
    assert!((s.recorded_s() - 24.0).abs() < 1e-9);
    // Each piece loses its first second: 22 s usable.
    let job = s.redesign_job().expect("22 s usable");
    assert!((job.seconds() - 22.0).abs() < 1e-9, "{}", job.seconds());
    let out = job.run();
    let RedesignOutcome::Applied(info) = out.clone() else {
        panic!("refused: {out:?}")
    };
    assert!(s.set_actuator(washout_console::ActuatorKind::Servo).is_err());
    s.set_driver(Driver::Human);
    s.set_actuator(washout_console::ActuatorKind::Servo).unwrap();
    let why = s.apply_redesign(RedesignOutcome::Applied(info)).unwrap_err();
    assert!(why.contains("force actuator"), "{why}");
    assert!(s.controller().is_none());
}

#[test]
fn the_supervisor_fades_support_out_when_the_pendulum_leaves_the_envelope() {
    let _serial = crate::SERIAL.blocking_lock();
    let mut s = simulated(3);
    s.set_support(true).unwrap();
    steps(&mut s, 3.0);
    assert!(s.support_requested());
    // A person who lets go: switch to the mouse (force actuator, mouse at the centre: no force).
    s.set_driver(Driver::Human);
    s.set_support(true).unwrap();
    s.set_mouse(0.0);
    let mut faded = false;
    while let Some(x) = s.step() {
        if !x.support {
            faded = true;
        }
    }
    assert!(faded, "the supervisor switched support off before the fall");
    assert!(s.take_notices().iter().any(|n| format!("{n:?}").contains("supervisor")));
}
