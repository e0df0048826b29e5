//! `washout::options`: the named design methods build the controller their documentation
//! describes (the spec written out here by hand from it), and bad settings are refused with
//! the setting's name.

use crate::common::*;
use nalgebra::DMatrix;
use washout_core::washout::options::{self, DesignOptions, Method};
use washout_core::washout::{
    self, DesignSpec, ModalSpec, ModalTarget, ModeSelection, ObserverChoice, StateFeedbackChoice,
};
use washout_core::{Domain, Error};

/// Plants of the existence condition (no pole near z = 1), seeded.
fn plants() -> Vec<washout_core::StateSpace> {
    let mut r = rng(7301);
    let mut out = Vec::new();
    while out.len() < 6 {
        let (n, ni, no) = (2 + out.len() % 3, 1 + out.len() % 2, 1);
        let p = plant(&mut r, n, ni, no, Domain::Discrete(0.05), out.len() % 2 == 1);
        if washout::existence(&p).is_ok() && washout::stabilizable_and_detectable(&p).is_ok() {
            out.push(p);
        }
    }
    out
}

#[test]
fn the_named_methods_design_what_their_documentation_says() {
    let mut designed = [0usize; 2];
    for (i, p) in plants().iter().enumerate() {
        let (n, r, m) = (p.nstates(), p.ninputs(), p.noutputs());
        // LQR: Q = q I + w CᵀC, R = r I; Kalman: qn I, rn I.
        let mut o = DesignOptions::default();
        o.method = Some(Method::Lqr);
        (o.state_weight, o.output_weight, o.input_weight) = (2.0, 3.0, 0.5);
        (o.process_noise, o.measurement_noise) = (0.7, 0.2);
        let by_hand = DesignSpec {
            state_feedback: StateFeedbackChoice::Lqr {
                q: DMatrix::identity(n, n) * 2.0 + p.c().transpose() * p.c() * 3.0,
                r: DMatrix::identity(r, r) * 0.5,
            },
            observer: ObserverChoice::Kalman {
                qn: DMatrix::identity(n, n) * 0.7,
                rn: DMatrix::identity(m, m) * 0.2,
            },
        };
        // Either both refuse or both give the same controller.
        match (options::design(p, None, &o), washout::design(p, &by_hand)) {
            (Ok(d), Ok(e)) => {
                assert_eq!(d.design.controller, e.controller, "plant {i}: LQR");
                designed[0] += 1;
            }
            (Err(_), Err(_)) => {}
            (a, b) => panic!("plant {i}: LQR: options {:?} vs by hand {:?}", a.err(), b.err()),
        }
        // Modal with ζ: the same ModalSpec for F and L.
        let mut o = DesignOptions::default();
        o.method = Some(Method::Modal);
        (o.zeta, o.max_damping, o.keep) = (Some(0.6), Some(0.4), 0.05);
        let select = ModeSelection {
            keep_near_steady_state: 0.05,
            max_damping: Some(0.4),
        };
        let by_hand = DesignSpec {
            state_feedback: StateFeedbackChoice::Modal(ModalSpec {
                select: select.clone(),
                target: ModalTarget::Damping(0.6),
            }),
            observer: ObserverChoice::Modal(ModalSpec {
                select,
                target: ModalTarget::Damping(0.6),
            }),
        };
        match (options::design(p, None, &o), washout::design(p, &by_hand)) {
            (Ok(d), Ok(e)) => {
                assert_eq!(d.design.controller, e.controller, "plant {i}: modal");
                designed[1] += 1;
            }
            (Err(_), Err(_)) => {}
            (a, b) => panic!("plant {i}: modal: options {:?} vs by hand {:?}", a.err(), b.err()),
        }
    }
    // Most of the plants must give a controller, or the comparison says little.
    assert!(
        designed.iter().all(|&d| d >= 4),
        "designed (LQR, modal): {designed:?} of 6"
    );
}

#[test]
fn pole_lists_select_the_pole_method_and_place_the_poles() {
    let p = &plants()[0];
    let mut r = rng(11);
    let mut o = DesignOptions::default();
    o.state_poles = Some(stable_poles(&mut r, p.nstates(), p.domain()));
    o.observer_poles = Some(stable_poles(&mut r, p.nstates(), p.domain()));
    assert_eq!(o.resolved_method(), Method::Poles);
    assert_eq!(DesignOptions::default().resolved_method(), Method::Lqr);
    let d = options::design(p, None, &o).expect("pole design");
    let mut want = o.state_poles.clone().unwrap();
    want.extend(o.observer_poles.clone().unwrap());
    assert!(pole_set_distance(&d.design.diagnostics.closed_loop_poles, &want) < 1e-8);
    assert!(d.h2.is_none() && d.method == Method::Poles);
}

#[test]
fn bad_settings_are_refused_with_their_name() {
    let p = &plants()[0];
    let refused = |o: &DesignOptions, word: &str| {
        let e = options::design(p, None, o).expect_err(word);
        assert_eq!(e.part, "settings", "{e}");
        assert!(matches!(e.error, Error::Invalid(_)), "{e}");
        assert!(e.to_string().contains(word), "{word} not in {e}");
    };
    for z in [0.0, 1.5, f64::NAN] {
        let mut o = DesignOptions::default();
        o.method = Some(Method::Modal);
        o.zeta = Some(z);
        refused(&o, "zeta");
    }
    for (name, set) in [
        (
            "state_weight",
            (|o: &mut DesignOptions| o.state_weight = -1.0) as fn(&mut DesignOptions),
        ),
        ("input_weight", |o| o.input_weight = f64::INFINITY),
        ("effort_weight", |o| o.effort_weight = f64::NAN),
        ("max_damping", |o| o.max_damping = Some(-0.1)),
    ] {
        let mut o = DesignOptions::default();
        set(&mut o);
        refused(&o, name);
    }
    let mut o = DesignOptions::default();
    o.method = Some(Method::Poles);
    refused(&o, "state_poles");
    o.method = Some(Method::H2);
    refused(&o, "k` and `noise_cov");
    assert!("h3".parse::<Method>().is_err() && "h2".parse::<Method>() == Ok(Method::H2));
}
