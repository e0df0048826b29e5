use nalgebra::DMatrix;
use washout_core::format::ModelFile;
use washout_core::washout::{self, DesignSpec, ObserverChoice, StateFeedbackChoice};
fn main() {
    let p = ModelFile::from_json(&std::fs::read_to_string("/tmp/c30.json").unwrap())
        .unwrap()
        .system;
    let n = p.nstates();
    let spec = DesignSpec {
        state_feedback: StateFeedbackChoice::Lqr {
            q: DMatrix::identity(n, n),
            r: DMatrix::identity(2, 2),
        },
        observer: ObserverChoice::Kalman {
            qn: DMatrix::identity(n, n),
            rn: DMatrix::identity(2, 2),
        },
    };
    let d = washout::design(&p, &spec).unwrap();
    let g = &d.diagnostics;
    println!(
        "structure {:?} cluster {:?} mismatch {:?}",
        g.structure_residual, g.pole_cluster_mismatch, g.pole_mismatch
    );
    println!(
        "norm Ahat {:e} Bhat {:e} Chat {:e} Dhat {:e}",
        d.controller.a().norm(),
        d.controller.b().norm(),
        d.controller.c().norm(),
        d.controller.d().norm()
    );
    let cl = p.closed_loop_with(&d.controller).unwrap();
    println!("norm Ac {:e}", cl.a().norm());
    let mut pr = g.predicted_poles.clone().unwrap();
    pr.sort_by(|a, b| a.re.total_cmp(&b.re));
    println!("pred {:?}", &pr[..4]);
    let mut c = g.closed_loop_poles.clone();
    c.sort_by(|a, b| a.re.total_cmp(&b.re));
    println!("cl {:?}", &c[..4]);
}
