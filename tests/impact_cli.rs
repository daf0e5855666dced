//! `preimpact impact`, `measure` and `identify`: JSON keys and values equal the library's, and bad
//! input exits non-zero with one `error:` line naming the problem.

mod common;
use common::{list, numbers, run, run_err, run_json};
use nalgebra::Vector3;
use preimpact::impact::{
    compute_contact_terms, identify, impact_measure_at, impulse, read_impact_file,
    ContactWorkspace, ImpactFile, MeasureWorkspace,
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

/// A table `v_before,v_after,peak_force,impulse,m_eff` of impacts on a power law
/// T = 3 ms (m/6)^0.4 (v/0.01)^-0.2 with a ±1 % deterministic wobble, e = 0.25, in a 3 × 3 grid.
fn power_law_table() -> String {
    let mut text = String::from("v_before,v_after,peak_force,impulse,m_eff\n");
    let mut k = 0.0;
    for m in [4.0, 6.0, 8.5] {
        for v in [0.005, 0.01, 0.02] {
            k += 1.0;
            let impulse = 1.25 * m * v;
            let t = 0.003
                * (m / 6.0f64).powf(0.4)
                * (v / 0.01f64).powf(-0.2)
                * (1.0 + 0.01 * f64::sin(k));
            text += &format!("{},{},{},{impulse},{m}\n", -v, 0.25 * v, impulse / t);
        }
    }
    text
}

#[test]
fn identify_fits_the_map_and_prints_the_librarys_fields() {
    let dir = std::env::temp_dir().join(format!("preimpact-identify-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("impacts.csv");
    std::fs::write(&f, power_law_table()).unwrap();
    let out = run_json(&["identify", f.to_str().unwrap(), "--json"]);
    let ImpactFile::Table(samples) = read_impact_file(&f).unwrap() else {
        panic!("a table");
    };
    let id = identify(&samples).unwrap();
    // Every field of the library's answer, under its own name, with the same value.
    let serde_json::Value::Object(lib) = serde_json::to_value(&id).unwrap() else {
        panic!("an object");
    };
    for key in [
        "restitution",
        "restitution_spread",
        "effective_duration",
        "effective_duration_spread",
        "mass_exponent",
        "speed_exponent",
        "reference_mass",
        "reference_speed",
        "mass_exponent_identified",
        "speed_exponent_identified",
        "mass_exponent_std_error",
        "speed_exponent_std_error",
        "duration_fit_rms",
        "impacts",
        "rejected",
        "notes",
        "samples",
    ] {
        assert!(lib.contains_key(key), "the library has no {key}");
        assert_eq!(out.get(key), lib.get(key), "{key}");
    }
    assert_eq!(
        out.len(),
        lib.len() + 1,
        "the library's fields and `material`"
    );
    assert_eq!(
        out["material"],
        serde_json::to_value(id.material(0.0).unwrap()).unwrap()
    );
    assert!((out["mass_exponent"].as_f64().unwrap() - 0.4).abs() < 0.03);
    assert!((out["speed_exponent"].as_f64().unwrap() + 0.2).abs() < 0.03);
    assert_eq!(out["samples"].as_array().unwrap().len(), 9);
    assert_eq!(out["samples"][8]["effective_mass"].as_f64(), Some(8.5));
    assert!((out["samples"][0]["restitution"].as_f64().unwrap() - 0.25).abs() < 1e-12);
    // The text form carries the same fields, one per line, and one row per impact.
    let text = run(&["identify", f.to_str().unwrap()]);
    assert!(text.status.success());
    let text = String::from_utf8(text.stdout).unwrap();
    for key in lib.keys().filter(|k| *k != "samples") {
        assert!(
            text.lines().any(|l| l.starts_with(&format!("{key}: "))),
            "{key}: {text}"
        );
    }
    assert!(text.lines().any(|l| l.starts_with("material: ")), "{text}");
    let rows: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("samples: "))
        .skip(1)
        .collect();
    assert_eq!(rows.len(), 9, "{text}");
    assert!(
        rows[8].trim().split(',').nth(4) == Some("8.5"),
        "{}",
        rows[8]
    );
    // Without the m_eff column: a = 0, flagged, and the reason printed.
    let plain: String = power_law_table()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_owned() + "\n")
        .collect();
    std::fs::write(&f, plain).unwrap();
    let out = run_json(&["identify", f.to_str().unwrap(), "--json"]);
    assert_eq!(out["mass_exponent_identified"], false);
    assert_eq!(out["mass_exponent"].as_f64(), Some(0.0));
    assert_eq!(out["reference_mass"].as_f64(), Some(1.0));
    assert!(
        out["notes"][0].as_str().unwrap().contains("m_eff"),
        "{:?}",
        out["notes"]
    );
    assert!(out["samples"][0]["effective_mass"].is_null());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn identify_errors_are_one_line_naming_the_problem() {
    let dir = std::env::temp_dir().join(format!("preimpact-identify-err-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("impacts.csv");
    std::fs::write(
        &f,
        "v_before,v_after,peak_force,impulse,m_eff\n-0.1,0.02,20,0.2,6\n-0.1,0.02,20,0.2,0\n",
    )
    .unwrap();
    let e = run_err(&["identify", f.to_str().unwrap()]);
    assert!(e.contains(":3:") && e.contains("m_eff"), "{e}");
    std::fs::write(&f, "t,v_n,f_n,m_eff\n0,0,0,6\n0.001,0,0,-1\n").unwrap();
    let e = run_err(&["identify", f.to_str().unwrap(), "--json"]);
    assert!(e.contains(":3:") && e.contains("m_eff"), "{e}");
    // T ∝ m³: outside the material's domain, which the controller would refuse.
    let mut text = String::from("v_before,v_after,peak_force,impulse,m_eff\n");
    for m in [4.0, 6.0, 8.0] {
        for v in [0.01, 0.02] {
            let impulse = 1.2 * m * v;
            text += &format!(
                "{},{},{},{impulse},{m}\n",
                -v,
                0.2 * v,
                impulse / (1e-4 * m * m * m)
            );
        }
    }
    std::fs::write(&f, text).unwrap();
    let e = run_err(&["identify", f.to_str().unwrap(), "--json"]);
    assert!(
        e.contains("identified mass exponent is 3") && e.contains("refuse"),
        "{e}"
    );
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
