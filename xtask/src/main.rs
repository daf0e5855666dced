//! Build tasks of the workspace (the cargo-xtask convention: `cargo xtask <task>`, an alias in
//! `.cargo/config.toml`).
//!
//! `cargo xtask fmu [--passthrough] [--out-dir DIR]` builds `preimpact-fmu` in release with
//! cargo-zigbuild for `x86_64-unknown-linux-gnu` linked against glibc 2.28 (so that it loads on
//! RHEL 8 / Ubuntu 20.04 and later; cargo-zigbuild and zig come from `.venv`, see
//! scripts/setup.sh), and writes two FMUs from the one binary (it exports both the `fmi2*` and the
//! `fmi3*` functions):
//! - `target/fmu/PreImpact.fmu`, FMI 2.0 Co-Simulation: `modelDescription.xml`,
//!   `binaries/linux64/PreImpact.so`, `resources/panda.urdf`, `documentation/index.html`;
//! - `target/fmu/PreImpact-fmi3.fmu`, FMI 3.0 Co-Simulation: the same with
//!   `binaries/x86_64-linux/PreImpact.so`.
//!
//! Both also carry `documentation/licenses/` (the project's licence and the notice of the Franka
//! description the URDF derives from). `--passthrough` builds with the `passthrough` feature (the
//! controller is skipped: a trivial FMU for overhead baselines) into `target/fmu/passthrough/`.
//!
//! `generationDateAndTime` is `SOURCE_DATE_EPOCH` if set, else the time of the last commit, else
//! now, so that rebuilding the same commit gives the same XML.

use preimpact_fmu::description::{model_description_fmi2, model_description_fmi3};
use preimpact_fmu::documentation::{index_html, licenses_txt, LICENSE_FILES};
use preimpact_fmu::MODEL_IDENTIFIER;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use zip::write::SimpleFileOptions;

type Result<T> = std::result::Result<T, String>;

const USAGE: &str = "usage: cargo xtask fmu [--passthrough] [--out-dir DIR]";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("fmu") => parse_fmu_args(&args[1..]).and_then(|o| package(&o)),
        Some("-h" | "--help") | None => {
            println!("{USAGE}");
            return if args.is_empty() {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            };
        }
        Some(other) => Err(format!("unknown task {other:?}\n{USAGE}")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

struct FmuOptions {
    passthrough: bool,
    out_dir: Option<PathBuf>,
}

fn parse_fmu_args(args: &[String]) -> Result<FmuOptions> {
    let mut o = FmuOptions {
        passthrough: false,
        out_dir: None,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--passthrough" => o.passthrough = true,
            "--out-dir" => {
                let dir = it
                    .next()
                    .ok_or_else(|| format!("--out-dir needs a directory\n{USAGE}"))?;
                o.out_dir = Some(PathBuf::from(dir));
            }
            other => return Err(format!("unknown argument {other:?}\n{USAGE}")),
        }
    }
    Ok(o)
}

/// The workspace root (xtask sits one level below it).
fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives inside the workspace")
        .to_path_buf()
}

fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .map(|d| if d.is_absolute() { d } else { root.join(d) })
        .unwrap_or_else(|| root.join("target"))
}

/// ISO 8601 UTC of `SOURCE_DATE_EPOCH`, else of the last commit, else of now.
fn generation_date(root: &Path) -> Result<String> {
    let from_git = || {
        let out = Command::new("git")
            .args(["log", "-1", "--format=%ct"])
            .current_dir(root)
            .output()
            .ok()?;
        String::from_utf8(out.stdout)
            .ok()?
            .trim()
            .parse::<i64>()
            .ok()
    };
    let epoch = match std::env::var("SOURCE_DATE_EPOCH") {
        Ok(s) => s
            .trim()
            .parse::<i64>()
            .map_err(|e| format!("SOURCE_DATE_EPOCH={s:?}: {e}"))?,
        Err(_) => from_git().unwrap_or_else(|| time::OffsetDateTime::now_utc().unix_timestamp()),
    };
    let t = time::OffsetDateTime::from_unix_timestamp(epoch)
        .map_err(|e| format!("time stamp {epoch}: {e}"))?;
    let format =
        time::macros::format_description!("[year]-[month]-[day]T[hour]:[minute]:[second]Z");
    t.format(&format).map_err(|e| format!("time stamp: {e}"))
}

/// The Rust target the FMU binary is built for. Cargo names the output directory after it
/// (`target/x86_64-unknown-linux-gnu/release/`).
const TARGET: &str = "x86_64-unknown-linux-gnu";

/// The newest glibc the binary may need: 2.28 is RHEL 8's and Debian 10's (Ubuntu 20.04 has 2.31),
/// so the FMU loads on the machines simulation tools still run on. A plain `cargo build` links
/// against the build machine's glibc (on Debian 12 the binary needed GLIBC_2.34); cargo-zigbuild
/// links with zig against glibc stubs of this version instead. tests/python/test_fmu_portable.py
/// checks it.
const GLIBC: &str = "2.28";

/// cargo-zigbuild and the Python that has zig (the `ziglang` package), both installed into the
/// repository's `.venv` by scripts/setup.sh from the pins in requirements.txt.
struct Zigbuild {
    cargo_zigbuild: PathBuf,
    python: PathBuf,
}

fn zigbuild(root: &Path) -> Result<Zigbuild> {
    let bin = root.join(".venv/bin");
    let z = Zigbuild {
        cargo_zigbuild: bin.join("cargo-zigbuild"),
        python: bin.join("python"),
    };
    for tool in [&z.cargo_zigbuild, &z.python] {
        if !tool.is_file() {
            return Err(format!(
                "{} not found: the FMU binary is linked by cargo-zigbuild (with zig from the \
                 `ziglang` package) against glibc {GLIBC}; run `bash scripts/setup.sh` to install \
                 both into .venv",
                tool.display()
            ));
        }
    }
    Ok(z)
}

/// Builds the cdylib with cargo-zigbuild for glibc [`GLIBC`] and returns its path.
fn build_library(root: &Path, passthrough: bool) -> Result<PathBuf> {
    let z = zigbuild(root)?;
    let mut cmd = Command::new(&z.cargo_zigbuild);
    cmd.current_dir(root)
        // cargo-zigbuild runs the cargo in $CARGO (the one running xtask). It looks for zig as
        // `<python> -m ziglang` (default `python3` on PATH, which need not be the venv's), then
        // as `zig` on PATH: name the venv's Python so that the pinned zig is the one used.
        .env("CARGO_ZIGBUILD_PYTHON_PATH", &z.python)
        .args(["zigbuild", "--release", "--locked", "--target"])
        .arg(format!("{TARGET}.{GLIBC}"))
        .args(["-p", "preimpact-fmu", "--lib"]);
    if passthrough {
        cmd.args(["--features", "passthrough"]);
    }
    let status = cmd
        .status()
        .map_err(|e| format!("running {}: {e}", z.cargo_zigbuild.display()))?;
    if !status.success() {
        return Err(format!(
            "cargo-zigbuild build of preimpact-fmu failed ({status}); if it cannot find zig, \
             run `bash scripts/setup.sh`"
        ));
    }
    let lib = target_dir(root).join(format!("{TARGET}/release/libpreimpact_fmu.so"));
    if !lib.is_file() {
        return Err(format!("{} was not built", lib.display()));
    }
    Ok(lib)
}

/// One file of an FMU archive: its path inside and its bytes.
struct Entry {
    path: String,
    bytes: Vec<u8>,
}

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| format!("reading {}: {e}", path.display()))
}

fn write_zip(path: &Path, entries: &[Entry]) -> Result<()> {
    let io = |e: std::io::Error| format!("writing {}: {e}", path.display());
    let tmp = path.with_extension("fmu.partial");
    let file = File::create(&tmp).map_err(io)?;
    let mut zip = zip::ZipWriter::new(file);
    let options = SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .unix_permissions(0o644);
    for e in entries {
        zip.start_file(e.path.as_str(), options)
            .map_err(|e| format!("writing {}: {e}", path.display()))?;
        zip.write_all(&e.bytes).map_err(io)?;
    }
    zip.finish()
        .map_err(|e| format!("writing {}: {e}", path.display()))?;
    // Replace atomically: an importer never sees half an FMU.
    std::fs::rename(&tmp, path).map_err(io)
}

fn package(o: &FmuOptions) -> Result<()> {
    let root = workspace_root();
    let lib = build_library(&root, o.passthrough)?;
    let out_dir = o.out_dir.clone().unwrap_or_else(|| {
        let d = target_dir(&root).join("fmu");
        if o.passthrough {
            d.join("passthrough")
        } else {
            d
        }
    });
    std::fs::create_dir_all(&out_dir)
        .map_err(|e| format!("creating {}: {e}", out_dir.display()))?;
    let date = generation_date(&root)?;
    let binary = read(&lib)?;
    // The licence files the entry point (license.txt) names, where the repository keeps them.
    let sources = [
        root.join("LICENSE"),
        root.join("models/LICENSE.franka_description"),
    ];
    for ((name, _), source) in LICENSE_FILES.iter().zip(&sources) {
        if source.file_name().and_then(|n| n.to_str()) != Some(name) {
            return Err(format!(
                "license.txt names {name}, packaged from {}",
                source.display()
            ));
        }
    }
    let shared = [
        ("resources/panda.urdf", root.join("models/panda.urdf")),
        ("documentation/licenses/LICENSE", root.join("LICENSE")),
        (
            "documentation/licenses/LICENSE.franka_description",
            root.join("models/LICENSE.franka_description"),
        ),
    ];
    let urdf = read(&shared[0].1)?;
    if urdf != preimpact_fmu::RESOURCE_URDF.as_bytes() {
        return Err(
            "models/panda.urdf differs from the URDF compiled into the FMU: rebuild".into(),
        );
    }
    for (version, file, platform, description) in [
        (
            2,
            format!("{MODEL_IDENTIFIER}.fmu"),
            "linux64",
            model_description_fmi2(&date),
        ),
        (
            3,
            format!("{MODEL_IDENTIFIER}-fmi3.fmu"),
            "x86_64-linux",
            model_description_fmi3(&date),
        ),
    ] {
        let mut entries = vec![
            Entry {
                path: "modelDescription.xml".into(),
                bytes: description.into_bytes(),
            },
            Entry {
                path: format!("binaries/{platform}/{MODEL_IDENTIFIER}.so"),
                bytes: binary.clone(),
            },
            Entry {
                path: "documentation/index.html".into(),
                bytes: index_html(version).into_bytes(),
            },
        ];
        for (inside, source) in &shared {
            entries.push(Entry {
                path: (*inside).into(),
                bytes: read(source)?,
            });
        }
        entries.push(Entry {
            path: "documentation/licenses/license.txt".into(),
            bytes: licenses_txt().into_bytes(),
        });
        let path = out_dir.join(file);
        write_zip(&path, &entries)?;
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        println!("wrote {} (FMI {version}.0, {size} bytes)", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_are_parsed_and_bad_ones_refused() {
        let args = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let o = parse_fmu_args(&args(&["--passthrough", "--out-dir", "x"])).unwrap();
        assert!(o.passthrough);
        assert_eq!(o.out_dir, Some(PathBuf::from("x")));
        assert!(parse_fmu_args(&args(&["--out-dir"])).is_err());
        assert!(parse_fmu_args(&args(&["--nope"])).is_err());
    }

    #[test]
    fn the_generation_date_is_iso_8601_utc() {
        std::env::set_var("SOURCE_DATE_EPOCH", "1700000000");
        let d = generation_date(&workspace_root()).unwrap();
        std::env::remove_var("SOURCE_DATE_EPOCH");
        assert_eq!(d, "2023-11-14T22:13:20Z");
    }
}
