//! `preimpact impact`, `measure` and `identify`: JSON keys and values equal the library's, and bad
//! input exits non-zero with one `error:` line naming the problem.

mod common;
use common::{list, numbers, run_err, run_json};
use nalgebra::Vector3;
use preimpact::impact::{
    compute_contact_terms, impact_measure_at, impulse, ContactWorkspace, MeasureWorkspace,
};
use preimpact::{sample_models, Data};

const Q: [f64; 7] = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8];
const DQ: [f64; 7] = [0.0, 0.1, 0.0, -0.1, 0.0, 0.05, 0.0];

#[test]
fn impact_json_equals_the_library() {
    let (q, dq) = (list(&Q), list(&DQ));
    let out = run_json(&[
        "impact",
        "--q",
        &q,
        "--dq",
        &dq,
        "--normal",
        "0,0,2",
        "--restitution",
        "0.22",
        "--desired-force",
        "20",
        "--json",
    ]);
    for key in [
        "omega",
        "impulse",
        "dq_jump",
        "approach_speed",
        "desired_impulse",
        "normal_velocity",
    ] {
        assert!(out.contains_key(key), "missing {key}");
    }
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let mut ws = ContactWorkspace::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let terms = compute_contact_terms(&model, &mut data, &mut ws, &Q, &DQ, tcp).unwrap();
    let imp = impulse(&terms, &Vector3::z(), 0.22).unwrap();
    assert!(imp.approaching);
    assert!((out["impulse"].as_f64().unwrap() - imp.magnitude).abs() < 1e-12);
    assert_eq!(
        numbers(&out["normal"]),
        vec![0.0, 0.0, 1.0],
        "the normal is normalised"
    );
    assert!((out["desired_impulse"].as_f64().unwrap() - 20.0 * 0.01).abs() < 1e-12);
    assert!(out["approach_speed"].as_f64().unwrap() > 0.0);
}

#[test]
fn measure_json_equals_the_library() {
    let out = run_json(&["measure", "--q", &list(&Q), "--json"]);
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let mut ws = MeasureWorkspace::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
    impact_measure_at(&model, &mut data, &mut ws, &Q, tcp).unwrap();
    assert_eq!(out["status"], "Ok");
    assert_eq!(out["w"].as_f64().unwrap(), ws.w);
    assert_eq!(
        numbers(&out["grad_w"]),
        ws.grad.iter().copied().collect::<Vec<_>>()
    );
}

#[test]
fn identify_reads_a_table() {
    let dir = std::env::temp_dir().join(format!("preimpact-identify-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("impacts.csv");
    std::fs::write(&f, "v_before,v_after,peak_force,impulse\n-0.1,0.02,20,0.2\n-0.2,0.04,40,0.4\n-0.1,0.02,30,0.3\n").unwrap();
    let out = run_json(&["identify", f.to_str().unwrap(), "--json"]);
    assert!((out["restitution"].as_f64().unwrap() - 0.2).abs() < 1e-12);
    assert!((out["effective_duration"].as_f64().unwrap() - 0.01).abs() < 1e-12);
    assert_eq!(out["impacts"].as_u64(), Some(3));
    std::fs::write(
        &f,
        "v_before,v_after,peak_force,impulse\n-0.1,0.02,twenty,0.2\n",
    )
    .unwrap();
    let e = run_err(&["identify", f.to_str().unwrap()]);
    assert!(e.contains(":2:") && e.contains("twenty"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_impact_arguments_are_one_error_line() {
    let (q, dq) = (list(&Q), list(&DQ));
    let cases: [(&[&str], &str); 7] = [
        (
            &[
                "impact",
                "--q",
                &q,
                "--dq",
                &dq,
                "--normal",
                "0,0,0",
                "--restitution",
                "0.2",
            ],
            "normal",
        ),
        (
            &[
                "impact",
                "--q",
                &q,
                "--dq",
                &dq,
                "--normal",
                "0,1",
                "--restitution",
                "0.2",
            ],
            "--normal",
        ),
        (
            &[
                "impact",
                "--q",
                &q,
                "--dq",
                &dq,
                "--normal",
                "0,0,1",
                "--restitution",
                "-0.5",
            ],
            "restitution",
        ),
        (
            &[
                "impact",
                "--q",
                &q,
                "--dq",
                &dq,
                "--normal",
                "0,0,1",
                "--restitution",
                "nan",
            ],
            "restitution",
        ),
        (
            &[
                "impact",
                "--q",
                &q,
                "--dq",
                &dq,
                "--normal",
                "0,0,1",
                "--restitution",
                "0.2",
                "--desired-force",
                "-3",
            ],
            "desired-force",
        ),
        (
            &[
                "impact",
                "--q",
                &q,
                "--dq",
                &dq,
                "--normal",
                "0,0,1",
                "--restitution",
                "0.2",
                "--contact-duration",
                "0",
            ],
            "contact duration",
        ),
        (&["measure", "--q", "1,2,3"], "--q"),
    ];
    for (args, needle) in cases {
        let e = run_err(args);
        assert!(e.contains(needle), "{args:?}: {e}");
    }
}
