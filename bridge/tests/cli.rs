//! The `preimpact-bridge` command line without a simulator: `layout` prints the canonical layout
//! and schema hash (what the Python codec is tested against), and every bad input — command
//! line, run file, FMU path, FMU variable names and types, zenoh configuration, `--record` files
//! that cannot be opened or written — exits 1 with exactly one `error:` line and nothing on
//! stdout.

mod common;

use common::{fmu_path, temp_dir};
use preimpact_bridge::protocol;
use std::process::Command;

fn bridge(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_preimpact-bridge"))
        .args(args)
        .output()
        .expect("run preimpact-bridge");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn layout_prints_the_generated_layout_and_hash() {
    for n in [7usize, 6] {
        let (code, out, _) = bridge(&["layout", "--joints", &n.to_string()]);
        assert_eq!(code, Some(0));
        let v: serde_json::Value = serde_json::from_str(out.trim()).expect("JSON");
        assert_eq!(v["layout"], protocol::layout(n));
        assert_eq!(v["schema"], protocol::schema_hex(protocol::schema(n)));
    }
    let (code, out, _) = bridge(&["layout"]);
    assert_eq!(code, Some(0));
    assert!(out.contains("f64[7]"), "7 joints by default: {out}");
}

fn one_error(args: &[&str], mentions: &str) {
    let (code, out, err) = bridge(args);
    assert_eq!(code, Some(1), "{args:?}: stderr {err}");
    assert!(out.is_empty(), "{args:?}: stdout {out}");
    let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "{args:?}: {err}");
    assert!(errors[0].contains(mentions), "{args:?}: {err}");
}

#[test]
fn bad_inputs_exit_1_with_one_error_line() {
    let dir = temp_dir("cli");
    let fmu = fmu_path("PreImpact.fmu");
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write");
        p.display().to_string()
    };
    let robot = |params: &str| {
        format!(
            r#"{{"fmu": {fmu:?}, "step_ns": 1000000, "steps": 10,
                "timeouts": {{"connect_ns": 100000000}}, "robots": [{{"id": "r", "parameters": {params}}}]}}"#
        )
    };
    let listen = ["--listen", "tcp/127.0.0.1:0"];
    let (code, _, err) = bridge(&["run"]);
    assert_eq!(code, Some(1), "a bad command line exits 1: {err}");
    assert!(
        err.starts_with("error:") && err.contains("--run-file"),
        "{err}"
    );
    one_error(&["layout", "--joints", "x"], "x");
    one_error(
        &["run", "--run-file", "/nonexistent/run.json"],
        "/nonexistent/run.json",
    );
    let bad_json = write("bad.json", "{".into());
    one_error(&["run", "--run-file", &bad_json], "bad.json");
    let unknown = write(
        "unknown.json",
        r#"{"fmu": "x.fmu", "step_ns": 1, "steps": 1, "robots": [{"id": "r"}], "colour": 1}"#
            .into(),
    );
    one_error(&["run", "--run-file", &unknown], "colour");
    let no_fmu = write(
        "nofmu.json",
        r#"{"fmu": "missing.fmu", "step_ns": 1, "steps": 1, "robots": [{"id": "r"}]}"#.into(),
    );
    one_error(&["run", "--run-file", &no_fmu], "missing.fmu");
    let ok = write("ok.json", robot("{}"));
    one_error(
        &[
            "run",
            "--run-file",
            &ok,
            "--zenoh-config",
            "/nonexistent/z.json5",
        ],
        "z.json5",
    );
    let bad_z = write("z.json5", "{ mode: ".into());
    one_error(
        &["run", "--run-file", &ok, "--zenoh-config", &bad_z],
        "z.json5",
    );
    let bad_param = write("param.json", robot(r#"{"no.such.variable": 1}"#));
    let mut args = vec!["run", "--run-file", &bad_param];
    args.extend(listen);
    one_error(&args, "no.such.variable");
    let bad_type = write("type.json", robot(r#"{"gains": "precise"}"#));
    let mut args = vec!["run", "--run-file", &bad_type];
    args.extend(listen);
    one_error(&args, "gains");
    one_error(&["echo", "--robot", "a/b"], "a/b");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn record_files_that_cannot_be_opened_or_written_exit_1() {
    let dir = temp_dir("clirec");
    let fmu = fmu_path("PreImpact.fmu");
    let run = dir.join("run.json");
    std::fs::write(
        &run,
        format!(
            r#"{{"fmu": {fmu:?}, "step_ns": 1000000, "steps": 10,
                "timeouts": {{"connect_ns": 100000000}}, "robots": [{{"id": "r"}}]}}"#
        ),
    )
    .expect("write");
    let run = run.display().to_string();
    // The robot's file is a directory: it cannot be opened.
    let busy = dir.join("busy");
    let busy_file = busy.join("r.fmu.csv");
    std::fs::create_dir_all(&busy_file).expect("mkdir");
    // The robot's file is the full device: it opens, its header cannot be written.
    let full = dir.join("full");
    std::fs::create_dir_all(&full).expect("mkdir");
    let full_file = full.join("r.fmu.csv");
    std::os::unix::fs::symlink("/dev/full", &full_file).expect("symlink");
    let cases = [(busy, busy_file), (full, full_file)].map(|(d, file)| {
        let d = d.display().to_string();
        let args = [
            "run",
            "--run-file",
            &run,
            "--record",
            &d,
            "--listen",
            "tcp/127.0.0.1:0",
        ];
        (bridge(&args), file.display().to_string())
    });
    let _ = std::fs::remove_dir_all(&dir);
    for ((code, out, err), file) in cases {
        assert_eq!(code, Some(1), "{file}: stderr {err}");
        assert!(out.is_empty(), "{file}: stdout {out}");
        let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(errors.len(), 1, "{err}");
        assert!(errors[0].contains(&file), "{err}");
    }
}

#[test]
fn no_simulator_is_lost_after_connect_ns() {
    let dir = temp_dir("nosim");
    let fmu = fmu_path("PreImpact-fmi3.fmu");
    let run = dir.join("run.json");
    std::fs::write(
        &run,
        format!(
            r#"{{"fmu": {fmu:?}, "step_ns": 1000000, "steps": 10,
                "timeouts": {{"connect_ns": 300000000}}, "robots": [{{"id": "alone"}}]}}"#
        ),
    )
    .expect("write");
    let (code, out, err) = bridge(&[
        "run",
        "--run-file",
        &run.display().to_string(),
        "--listen",
        "tcp/127.0.0.1:0",
    ]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(code, Some(3), "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("JSON on stdout");
    assert_eq!(v["robots"][0]["result"], "lost");
    assert!(err.contains("alone"), "the table names the robot: {err}");
}
