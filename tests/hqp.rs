mod hqp_common;
use hqp_common::*;
use preimpact::hqp::{ClarabelHqp, DenseHqp, HqpSettings, LevelStatus};

#[test]
fn scratch_compare() {
    let mut rng = Rng(1);
    let mut stats = std::collections::BTreeMap::new();
    for it in 0..2000 {
        let p = mixed_problem(&mut rng);
        let mut d = DenseHqp::new(&p, HqpSettings::default()).unwrap();
        let mut c = ClarabelHqp::new(&p, HqpSettings::default()).unwrap();
        let sd = d.solve(&p).unwrap().clone();
        let sc = c.solve(&p).unwrap().clone();
        let key = format!("{:?} vs {:?}", sd.status, sc.status);
        *stats.entry(key.clone()).or_insert(0) += 1;
        if sd.status != sc.status {
            if stats[&key] < 3 {
                println!("{it}: {key}");
            }
            continue;
        }
        let mut worst: f64 = 0.0;
        for k in 0..p.levels.len() {
            worst = worst.max((sd.objective[k] - sc.objective[k]).abs() / scale(&p, k));
        }
        let dchi = (&sd.chi - &sc.chi).amax();
        let vd = violation(&p, &sd.chi);
        if worst > 1e-6 || vd > 1e-8 || (d.free_dimension() == 0 && dchi > 1e-6) {
            *stats.entry("BAD".into()).or_insert(0) += 1;
            if stats["BAD"] < 15 {
                println!("{it}: obj diff {worst:e} dchi {dchi:e} viol {vd:e} free {} obj d {:?} c {:?} iters {:?} {:?}", d.free_dimension(), sd.objective, sc.objective, sd.iterations, sc.iterations);
            }
        }
    }
    println!("{stats:#?}");
    let _ = LevelStatus::Optimal;
}
