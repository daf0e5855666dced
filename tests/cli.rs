//! The `preimpact` binary: `model --json` prints one JSON object whose pose, Jacobian, M, g,
//! RNEA torque, friction and J̇q̇ equal the library's; bad arguments exit non-zero with exactly one
//! `error:` line naming the problem; `replay-dynamics` on the bundled recording reports small
//! finite RMS residuals, and malformed recordings are errors naming the line.

use nalgebra::Matrix6xX;
use preimpact::algorithm::{
    compute_mass_and_gravity, frame_classical_acceleration_bias, frame_jacobian, frame_placement,
    rnea,
};
use preimpact::{sample_models, Data, GazFriction};
use std::path::{Path, PathBuf};

const Q: [f64; 7] = [0.3, -0.4, 0.5, -1.8, 0.6, 1.9, -0.7];
const DQ: [f64; 7] = [0.5, -0.4, 0.3, -0.6, 0.7, -0.8, 0.9];
const DDQ: [f64; 7] = [1.0, -2.0, 3.0, -1.0, 2.0, -3.0, 1.5];

mod common;
use common::{assert_close, list, matrix, numbers, run_err, run_json};

#[test]
fn model_json_has_the_documented_keys() {
    let out = run_json(&["model", "--q", &list(&Q), "--json"]);
    let mut keys: Vec<&str> = out.keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(keys, ["J", "M", "frame", "g", "position", "rotation"]);
    assert_eq!(out["frame"], sample_models::PANDA_TCP);
    assert_eq!(numbers(&out["position"]).len(), 3);
    matrix(&out["rotation"], 3, 3);
    matrix(&out["J"], 6, 7);
    matrix(&out["M"], 7, 7);
    assert_eq!(numbers(&out["g"]).len(), 7);
}

#[test]
fn model_json_equals_the_library() {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    for frame_name in [sample_models::PANDA_TCP, "panda_link4"] {
        let out = run_json(&[
            "model",
            "--q",
            &list(&Q),
            "--dq",
            &list(&DQ),
            "--ddq",
            &list(&DDQ),
            "--frame",
            frame_name,
            "--json",
        ]);
        let mut keys: Vec<&str> = out.keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            ["J", "Jdot_dq", "M", "frame", "friction", "g", "position", "rotation", "tau_id"]
        );
        assert_eq!(out["frame"], frame_name);
        let frame = model.frame_id(frame_name).expect("known frame");

        compute_mass_and_gravity(&model, &mut data, &Q).expect("valid q");
        let m: Vec<f64> = matrix(&out["M"], 7, 7).concat();
        // Row-major in JSON; M is symmetric, but compare row by row anyway.
        let m_lib: Vec<f64> = (0..7)
            .flat_map(|r| (0..7).map(move |c| (r, c)))
            .map(|(r, c)| data.mass_matrix[(r, c)])
            .collect();
        assert_close("M", &m, &m_lib);
        assert_close("g", &numbers(&out["g"]), data.gravity_torque.as_slice());

        let placement = frame_placement(&model, &data, frame);
        assert_close(
            "position",
            &numbers(&out["position"]),
            placement.translation.as_slice(),
        );
        let rot: Vec<f64> = matrix(&out["rotation"], 3, 3).concat();
        let rot_lib: Vec<f64> = (0..9).map(|k| placement.rotation[(k / 3, k % 3)]).collect();
        assert_close("rotation", &rot, &rot_lib);
        let mut jac = Matrix6xX::zeros(7);
        frame_jacobian(&model, &data, frame, &mut jac).expect("valid frame");
        let j: Vec<f64> = matrix(&out["J"], 6, 7).concat();
        let j_lib: Vec<f64> = (0..42).map(|k| jac[(k / 7, k % 7)]).collect();
        assert_close("J", &j, &j_lib);

        rnea(&model, &mut data, &Q, &DQ, &DDQ).expect("valid input");
        assert_close("tau_id", &numbers(&out["tau_id"]), data.tau.as_slice());
        let mut tf = [0.0; 7];
        GazFriction::panda()
            .torque_into(&DQ, &mut tf)
            .expect("valid dq");
        assert_close("friction", &numbers(&out["friction"]), &tf);
        let b = frame_classical_acceleration_bias(&model, &mut data, &Q, &DQ, frame)
            .expect("valid input");
        let b_lib = [b.linear.as_slice(), b.angular.as_slice()].concat();
        assert_close("Jdot_dq", &numbers(&out["Jdot_dq"]), &b_lib);
    }
}

#[test]
fn model_json_with_payload_equals_the_library() {
    let plain = run_json(&["model", "--q", &list(&Q), "--json"]);
    let loaded = run_json(&[
        "model",
        "--q",
        &list(&Q),
        "--payload-mass",
        "1.5",
        "--payload-com",
        "0,-0.01,0.05",
        "--payload-inertia",
        "0.001,0.002,0.003,0.0001,0,0",
        "--json",
    ]);
    let model = sample_models::panda();
    let tcp = model.frame_id(sample_models::PANDA_TCP).expect("TCP frame");
    let mut data = Data::new(&model);
    let inertia = nalgebra::Matrix3::new(0.001, 0.0001, 0.0, 0.0001, 0.002, 0.0, 0.0, 0.0, 0.003);
    let payload = preimpact::Payload {
        mass: 1.5,
        com: nalgebra::Vector3::new(0.0, -0.01, 0.05),
        inertia_com: inertia,
    };
    data.set_payload(&model, tcp, payload)
        .expect("valid payload");
    compute_mass_and_gravity(&model, &mut data, &Q).expect("valid q");
    let m_lib: Vec<f64> = (0..49).map(|k| data.mass_matrix[(k / 7, k % 7)]).collect();
    assert_close("M", &matrix(&loaded["M"], 7, 7).concat(), &m_lib);
    assert_close("g", &numbers(&loaded["g"]), data.gravity_torque.as_slice());
    assert_ne!(plain["M"], loaded["M"]);
    assert_ne!(plain["g"], loaded["g"]);
}

#[test]
fn model_with_only_ddq_reports_rnea_at_zero_velocity() {
    let out = run_json(&["model", "--q", &list(&Q), "--ddq", &list(&DDQ), "--json"]);
    assert!(out.contains_key("tau_id") && out.contains_key("friction"));
    assert!(!out.contains_key("Jdot_dq"), "J̇q̇ needs --dq");
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    rnea(&model, &mut data, &Q, &[0.0; 7], &DDQ).expect("valid input");
    assert_close("tau_id", &numbers(&out["tau_id"]), data.tau.as_slice());
    assert_close("friction", &numbers(&out["friction"]), &[0.0; 7]);
}

#[test]
fn wrong_number_of_values_is_one_error_line() {
    let line = run_err(&["model", "--q", &list(&Q[..6])]);
    assert!(
        line.contains("--q") && line.contains('7') && line.contains('6'),
        "{line}"
    );
    let line = run_err(&["model", "--q", &list(&Q), "--dq", "1,2,3,4,5,6,7,8"]);
    assert!(line.contains("--dq") && line.contains('8'), "{line}");
}

#[test]
fn non_finite_values_are_one_error_line() {
    for bad in ["NaN", "nan", "inf", "-inf"] {
        let mut fields: Vec<String> = Q.iter().map(f64::to_string).collect();
        fields[2] = bad.to_owned();
        let line = run_err(&["model", "--q", &fields.join(",")]);
        assert!(
            line.contains("--q") && line.contains("value 3"),
            "{bad}: {line}"
        );
        assert!(line.contains("finite"), "{bad}: {line}");
    }
}

#[test]
fn non_numbers_are_one_error_line() {
    let line = run_err(&["model", "--q", "0,0,zero,-1.5,0,1.5,0"]);
    assert!(line.contains("--q") && line.contains("zero"), "{line}");
    let line = run_err(&["model", "--q", &list(&Q), "--ddq", "0,0,0,0,0,0,1..2"]);
    assert!(line.contains("--ddq") && line.contains("1..2"), "{line}");
}

#[test]
fn unknown_frame_is_one_error_line() {
    let line = run_err(&["model", "--q", &list(&Q), "--frame", "panda_link99"]);
    assert!(line.contains("panda_link99"), "{line}");
    let line = run_err(&[
        "model",
        "--q",
        &list(&Q),
        "--payload-mass",
        "1",
        "--payload-frame",
        "nowhere",
    ]);
    assert!(line.contains("nowhere"), "{line}");
}

#[test]
fn unreadable_urdf_is_one_error_line() {
    let path = "models/does_not_exist.urdf";
    let line = run_err(&["model", "--q", &list(&Q), "--urdf", path]);
    assert!(line.contains(path), "{line}");
}

#[test]
fn negative_payload_mass_is_one_error_line() {
    let line = run_err(&["model", "--q", &list(&Q), "--payload-mass", "-1"]);
    assert!(line.contains("payload") && line.contains("mass"), "{line}");
}

#[test]
fn negative_payload_mass_given_with_equals_is_one_error_line() {
    let line = run_err(&["model", "--q", &list(&Q), "--payload-mass=-1"]);
    assert!(line.contains("payload") && line.contains("mass"), "{line}");
}

#[test]
fn payload_on_a_world_frame_is_one_error_line() {
    let line = run_err(&[
        "model",
        "--q",
        &list(&Q),
        "--payload-mass",
        "1",
        "--payload-frame",
        "panda_link0",
    ]);
    assert!(line.contains("panda_link0"), "{line}");
}

fn recording_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/recording.csv")
}

#[test]
fn replay_dynamics_on_the_bundled_recording() {
    let path = recording_path();
    let out = run_json(&[
        "replay-dynamics",
        path.to_str().expect("UTF-8 path"),
        "--json",
    ]);
    let mut keys: Vec<&str> = out.keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(keys, ["rms", "samples"]);
    assert_eq!(out["samples"], 13778);
    let rms = numbers(&out["rms"]);
    assert_eq!(rms.len(), 7);
    for (i, r) in rms.iter().enumerate() {
        assert!(
            r.is_finite() && *r >= 0.0 && *r < 5.0,
            "joint {}: RMS {r} N·m",
            i + 1
        );
    }
    // Not vacuous: the recording has torques the model must explain; a residual of exactly
    // zero on every joint would mean nothing was compared.
    assert!(rms.iter().any(|&r| r > 0.0));
}

/// A fresh directory under the system temp dir, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let dir =
            std::env::temp_dir().join(format!("preimpact-cli-test-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create temp dir");
        TempDir(dir)
    }

    fn write(&self, name: &str, text: &str) -> String {
        let path = self.0.join(name);
        std::fs::write(&path, text).expect("write temp file");
        path.to_str().expect("UTF-8 path").to_owned()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const HEADER: &str =
    "t,q1,q2,q3,q4,q5,q6,q7,dq1,dq2,dq3,dq4,dq5,dq6,dq7,tau1,tau2,tau3,tau4,tau5,tau6,tau7";

/// A valid recording row at time `t`.
fn row(t: f64) -> String {
    let mut fields = vec![t.to_string()];
    fields.extend(Q.iter().map(f64::to_string));
    fields.extend(std::iter::repeat_n("0".to_owned(), 14));
    fields.join(",")
}

#[test]
fn a_valid_small_recording_replays() {
    let dir = TempDir::new("valid");
    let text = [
        HEADER.to_owned(),
        row(0.0),
        row(0.001),
        row(0.002),
        row(0.004),
    ]
    .join("\n");
    let path = dir.write("ok.csv", &text);
    let out = run_json(&["replay-dynamics", &path, "--json"]);
    assert_eq!(out["samples"], 4);
    // The arm holds still with zero measured torque: the residual is the gravity torque.
    let rms = numbers(&out["rms"]);
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    preimpact::algorithm::generalized_gravity(&model, &mut data, &Q).expect("valid q");
    assert_close("rms", &rms, data.gravity_torque.abs().as_slice());
}

#[test]
fn malformed_recordings_are_errors_naming_the_line() {
    let dir = TempDir::new("malformed");
    let mut bad_field = row(0.001);
    bad_field = bad_field.replacen(",0,", ",zero,", 1);
    let cases = [
        (
            "bad field on line 3",
            vec![HEADER.to_owned(), row(0.0), bad_field],
            ":3:",
            "zero",
        ),
        (
            "wrong header",
            vec![HEADER.replace("dq3", "v3"), row(0.0), row(0.001)],
            ":1:",
            "v3",
        ),
        (
            "time not increasing",
            vec![HEADER.to_owned(), row(0.0), row(0.001), row(0.001)],
            ":4:",
            "increase",
        ),
        (
            "time decreasing",
            vec![HEADER.to_owned(), row(0.0), row(0.002), row(0.001)],
            ":4:",
            "increase",
        ),
        (
            "short row",
            vec![HEADER.to_owned(), row(0.0), "0.001,1,2,3".to_owned()],
            ":3:",
            "fields",
        ),
    ];
    for (k, (what, lines, at, mentions)) in cases.into_iter().enumerate() {
        let path = dir.write(&format!("case{k}.csv"), &lines.join("\n"));
        let line = run_err(&["replay-dynamics", &path, "--json"]);
        assert!(line.contains(&format!("{path}{at}")), "{what}: {line}");
        assert!(line.contains(mentions), "{what}: {line}");
    }
    let missing = dir.0.join("missing.csv");
    let line = run_err(&[
        "replay-dynamics",
        missing.to_str().expect("UTF-8"),
        "--json",
    ]);
    assert!(line.contains("missing.csv"), "{line}");
}

#[test]
fn replay_dynamics_writes_the_model_torques_per_sample() {
    let dir = TempDir::new("torques");
    // q held, q̇ constant: the estimated q̈ is 0, so every row is RNEA(q, q̇, 0) + τ_f(q̇),
    // which `preimpact model --q --dq --ddq 0` prints as tau_id + friction.
    let sample = |t: f64| {
        let mut fields = vec![t.to_string()];
        fields.extend(Q.iter().map(f64::to_string));
        fields.extend(DQ.iter().map(f64::to_string));
        fields.extend(std::iter::repeat_n("0".to_owned(), 7));
        fields.join(",")
    };
    let times = [0.0, 0.001, 0.002, 0.0035, 0.005];
    let text: Vec<String> = std::iter::once(HEADER.to_owned())
        .chain(times.iter().map(|t| sample(*t)))
        .collect();
    let path = dir.write("rec.csv", &text.join("\n"));
    let csv = dir.0.join("torques.csv");
    let csv_arg = csv.to_str().expect("UTF-8 path");
    let out = run_json(&["replay-dynamics", &path, "--json", "--torques-csv", csv_arg]);
    assert_eq!(out["samples"], times.len());
    let written = std::fs::read_to_string(&csv).expect("torques CSV written");
    let mut lines = written.lines();
    assert_eq!(
        lines.next(),
        Some("t,tau_model1,tau_model2,tau_model3,tau_model4,tau_model5,tau_model6,tau_model7")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().expect("a number")).collect())
        .collect();
    assert_eq!(rows.len(), times.len(), "one row per sample");
    let model_out = run_json(&[
        "model",
        "--q",
        &list(&Q),
        "--dq",
        &list(&DQ),
        "--ddq",
        &list(&[0.0; 7]),
        "--json",
    ]);
    let expected: Vec<f64> = numbers(&model_out["tau_id"])
        .iter()
        .zip(numbers(&model_out["friction"]))
        .map(|(t, f)| t + f)
        .collect();
    for (row, t) in rows.iter().zip(times) {
        assert_eq!(row.len(), 8);
        assert_eq!(row[0], t);
        for (i, (got, want)) in row[1..].iter().zip(&expected).enumerate() {
            assert!(
                (got - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "t = {t}: tau_model{} = {got}, model says {want}",
                i + 1
            );
        }
    }
    // The residual the RMS reports is measured (0) − τ_model: the RMS equals |τ_model|.
    for (rms, want) in numbers(&out["rms"]).iter().zip(&expected) {
        assert!(
            (rms - want.abs()).abs() <= 1e-6 * (1.0 + want.abs()),
            "{rms} vs {want}"
        );
    }
}

/// A reader that stops early (`preimpact frames | head -0`): the write fails with a broken pipe,
/// and the command ends quietly with success instead of panicking (Rust's `println!` panics on
/// it: exit 101, "failed printing to stdout"). Every command prints through the same macro.
#[test]
fn a_closed_pipe_ends_the_command_quietly() {
    use std::process::{Command, Stdio};
    for args in [
        &["frames"][..],
        &["model", "--q", &list(&Q)],
        &["replay-dynamics", "data/recording.csv"],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_preimpact"))
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn preimpact");
        // Close the read end before the child writes (it loads the model first).
        drop(child.stdout.take());
        let out = child.wait_with_output().expect("wait");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success(),
            "{args:?}: {:?}, stderr: {stderr}",
            out.status
        );
        assert!(stderr.is_empty(), "{args:?}: stderr {stderr}");
    }
}
