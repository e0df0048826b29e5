//! Design a washout controller for the inclined-rail pendulum and run it in real time against
//! the linear plant with an unknown operating point: the support input washes out.
//!
//! `cargo run --release -p washout-core --example pendulum_loop`

use nalgebra::{DMatrix, DVector};
use washout_core::runtime::ControllerRuntime;
use washout_core::washout::{self, DesignSpec, ObserverChoice, StateFeedbackChoice};
use washout_core::{StateSpace, C64};

fn main() -> washout_core::Result<()> {
    // docs/plant.md, minimal model [θ − α, θ̇], force input: θ/F = −5.8949/(s² − 17.105).
    let pc = StateSpace::continuous(
        DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 17.105, 0.0]),
        DMatrix::from_row_slice(2, 1, &[0.0, -5.8949]),
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        DMatrix::zeros(1, 1),
    )?;
    let plant = pc.c2d(0.02, washout_core::lti::Discretization::Zoh)?;
    println!("plant poles (z): {:?}", plant.poles()?);
    let real = |v: &[f64]| v.iter().map(|&x| C64::new(x, 0.0)).collect::<Vec<_>>();
    let spec = DesignSpec {
        state_feedback: StateFeedbackChoice::Poles(real(&[0.9, 0.85])),
        observer: ObserverChoice::Poles(real(&[0.8, 0.75])),
    };
    let design = washout::design(&plant, &spec)?;
    println!("closed-loop poles: {:?}", design.diagnostics.closed_loop_poles);
    println!("|K(1)| = {:.2e}", design.diagnostics.blocking_residual);

    // Real-time loop: y = θ = α + C x (the controller never learns α), u from the runtime.
    let alpha = 0.18;
    let mut rt = ControllerRuntime::new(&design.controller, 0.5)?;
    rt.set_support(true);
    let mut x = DVector::from_vec(vec![0.02, 0.0]); // start 0.02 rad off the vertical
    for k in 0..=1500 {
        let y = alpha + (plant.c() * &x)[0];
        let u = rt.step(&[y])?[0];
        if k % 250 == 0 {
            println!(
                "t = {:5.2} s   θ − α = {:+.2e} rad   u = {:+.2e} N   gain {:.2}",
                k as f64 * 0.02,
                y - alpha,
                u,
                rt.status().gain
            );
        }
        x = plant.a() * &x + plant.b() * u;
    }
    Ok(())
}
