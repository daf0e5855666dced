//! Walker's dynamic impact measure (eq. 12) with its exact gradient, against the cost of the
//! same gradient by central finite differences (14 evaluations of w, each with its own M and J),
//! measured in the same run; and the contact model (eq. 10–11) at the TCP.
//!
//! `cargo bench --bench impact` prints p50/p99 per call of each, and the ratio.

use preimpact::algorithm::compute_mass_and_gravity;
use preimpact::impact::{
    compute_contact_terms, impact_measure_at, impact_measure_value, impulse, ContactWorkspace,
    MeasureWorkspace,
};
use preimpact::{sample_models, Data};
use std::hint::black_box;
use support::percentiles;

mod support;

fn main() {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let mut ws = MeasureWorkspace::new(&model);
    let mut cws = ContactWorkspace::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).expect("TCP frame");
    let qs: Vec<Vec<f64>> = (0..64)
        .map(|k| {
            (0..7)
                .map(|i| {
                    let l = model.joints[i].limits;
                    let s = 0.1 + 0.8 * (((k * 7 + i * 13) % 64) as f64 / 63.0);
                    l.lower + s * (l.upper - l.lower)
                })
                .collect()
        })
        .collect();
    let (analytic, _) = percentiles("w + exact grad w", 16, 5000, |k| {
        impact_measure_at(&model, &mut data, &mut ws, black_box(&qs[k % 64]), tcp)
            .expect("valid q");
        black_box(&ws.grad);
    });
    let mut grad = [0.0; 7];
    let mut value_at = |q: &[f64], ws: &mut MeasureWorkspace| {
        compute_mass_and_gravity(&model, &mut data, q).expect("valid q");
        impact_measure_value(&model, &data, ws, tcp).expect("valid frame");
        ws.w
    };
    let (single, _) = percentiles("w alone (FK + M + J + w)", 16, 5000, |k| {
        black_box(value_at(&qs[k % 64], &mut ws));
    });
    let (fd, _) = percentiles("w + central-FD grad (1+14 evals)", 4, 5000, |k| {
        let q = &qs[k % 64];
        value_at(q, &mut ws);
        let mut qh = q.clone();
        for i in 0..7 {
            qh[i] = q[i] + 1e-6;
            let wp = value_at(&qh, &mut ws);
            qh[i] = q[i] - 1e-6;
            let wm = value_at(&qh, &mut ws);
            grad[i] = (wp - wm) / 2e-6;
            qh[i] = q[i];
        }
        black_box(&grad);
    });
    println!(
        "ratio (FD / exact): {:.1}x; exact gradient costs {:.1} evaluations of w",
        fd / analytic,
        analytic / single
    );
    let dq = [0.0, 0.1, 0.0, -0.1, 0.0, 0.05, 0.0];
    let normal = nalgebra::Vector3::z();
    percentiles("contact terms + impulse (eq. 10-11)", 16, 5000, |k| {
        let t = compute_contact_terms(&model, &mut data, &mut cws, &qs[k % 64], &dq, tcp)
            .expect("valid state");
        black_box(impulse(&t, &normal, 0.22).expect("valid normal"));
    });
}
