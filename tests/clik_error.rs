//! Where the CLIK error of eq. 4 is taken: at q* (the reference pose) or at the measured q, as the
//! paper writes x. `clik.error_from` chooses (`reference`, the default, or `measured`); level 1's
//! right-hand side `ẋ_d + K_p e` shows which pose entered e.

use preimpact::algorithm::{forward_kinematics, frame_placement};
use preimpact::control::{ClikErrorFrom, Controller, Scenario, Targets};
use preimpact::tasks::pose_error;
use preimpact::{sample_models, Data, Model};

const READY: [f64; 7] = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];

fn tool_pose(model: &Model, q: &[f64]) -> preimpact::spatial::Se3 {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q).unwrap();
    frame_placement(
        model,
        &data,
        model.frame_id(sample_models::PANDA_TCP).unwrap(),
    )
}

/// Level 1's b after a step at READY and a second step at READY + δ (q* stays near READY), and
/// the b expected with e taken at q* and at q.
fn level1(scenario: &str) -> ([f64; 6], [f64; 6], [f64; 6]) {
    let mut ctl = Controller::new(Scenario::from_json(scenario).unwrap()).unwrap();
    let targets = Targets::default();
    ctl.step(0.0, &READY, &[0.0; 7], &targets).unwrap();
    let q_star = ctl.state().q_star.clone();
    let mut q = READY;
    q[1] += 0.05;
    q[3] -= 0.04;
    ctl.step(0.001, &q, &[0.0; 7], &targets).unwrap();
    let b: Vec<f64> = ctl.hqp_problem().levels[0].b.iter().copied().collect();
    // The planner holds the first step's tool pose at rest: ẋ_d = 0.
    let model = ctl.model();
    let desired = tool_pose(model, &READY);
    let gains = ctl.scenario().clik.gains;
    let expect = |x: &[f64]| {
        let e = pose_error(&desired, &tool_pose(model, x));
        std::array::from_fn(|r| gains[r] * e[r])
    };
    (b.try_into().unwrap(), expect(&q_star), expect(&q))
}

fn close(a: &[f64; 6], b: &[f64; 6]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
}

#[test]
fn the_default_is_the_reference_pose() {
    assert_eq!(
        Scenario::default().clik.error_from,
        ClikErrorFrom::Reference
    );
    let (b, at_reference, at_measured) = level1("{}");
    assert!(close(&b, &at_reference), "{b:?} vs {at_reference:?}");
    assert!(
        !close(&b, &at_measured),
        "q and q* differ by 5 cm at the tool"
    );
    let (explicit, _, _) = level1(r#"{"clik": {"error_from": "reference"}}"#);
    assert_eq!(b, explicit);
}

#[test]
fn measured_takes_the_error_at_the_measured_pose() {
    let (b, at_reference, at_measured) = level1(r#"{"clik": {"error_from": "measured"}}"#);
    assert!(close(&b, &at_measured), "{b:?} vs {at_measured:?}");
    assert!(!close(&b, &at_reference));
}

#[test]
fn other_values_are_refused_with_the_field() {
    let e = Scenario::from_json(r#"{"clik": {"error_from": "desired"}}"#).unwrap_err();
    let m = e.to_string();
    assert!(m.contains("desired") && m.contains("reference"), "{m}");
}
