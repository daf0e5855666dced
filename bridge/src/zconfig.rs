//! The zenoh configuration (PROTOCOL.md, "Zenoh configuration"): a json5 file, by default the
//! shipped `bridge/config/zenoh-loopback.json5` of the source tree, with the listen / connect
//! endpoints of the command line written over it.

use std::path::{Path, PathBuf};

/// The endpoint the bridge listens on when neither `--listen` nor `--connect` is given.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// A zenoh configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file is missing or not a valid zenoh configuration.
    #[error("zenoh config {path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// zenoh's message.
        message: String,
    },
    /// An endpoint zenoh refuses.
    #[error("zenoh config: {key} = {value}: {message}")]
    Endpoint {
        /// `listen/endpoints` or `connect/endpoints`.
        key: &'static str,
        /// The JSON written.
        value: String,
        /// zenoh's message.
        message: String,
    },
    /// The session could not be opened (e.g. the listen port is taken).
    #[error("cannot open the zenoh session: {0}")]
    Open(String),
}

/// `bridge/config/zenoh-loopback.json5` of the source tree this binary was built from.
pub fn default_config_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/zenoh-loopback.json5")
}

/// Loads `path` (or [`default_config_path`]) and sets the endpoints: `listen` / `connect` as
/// given, and [`DEFAULT_LISTEN`] when both are empty.
pub fn load(
    path: Option<&Path>,
    listen: &[String],
    connect: &[String],
) -> Result<zenoh::Config, ConfigError> {
    let path = path.map_or_else(default_config_path, Path::to_owned);
    if !path.is_file() {
        return Err(ConfigError::File {
            path,
            message: "no such file".into(),
        });
    }
    let mut config = zenoh::Config::from_file(&path).map_err(|e| ConfigError::File {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let default_listen = [DEFAULT_LISTEN.to_owned()];
    let listen = if listen.is_empty() && connect.is_empty() {
        &default_listen[..]
    } else {
        listen
    };
    for (key, endpoints) in [("listen/endpoints", listen), ("connect/endpoints", connect)] {
        if endpoints.is_empty() {
            continue;
        }
        let value = serde_json::to_string(endpoints).map_err(|e| ConfigError::Endpoint {
            key,
            value: format!("{endpoints:?}"),
            message: e.to_string(),
        })?;
        config
            .insert_json5(key, &value)
            .map_err(|e| ConfigError::Endpoint {
                key,
                value: value.clone(),
                message: e.to_string(),
            })?;
    }
    Ok(config)
}

/// Opens a session with `config` (sync API).
pub fn open(config: zenoh::Config) -> Result<zenoh::Session, ConfigError> {
    use zenoh::Wait as _;
    zenoh::open(config)
        .wait()
        .map_err(|e| ConfigError::Open(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_loads_with_overrides() {
        let c = load(None, &[], &[]).expect("shipped config");
        let listen = c.get_json("listen/endpoints").expect("listen");
        assert!(listen.contains("tcp/127.0.0.1:7447"), "{listen}");
        let c = load(None, &[], &["tcp/127.0.0.1:7555".into()]).expect("connect");
        assert!(c
            .get_json("connect/endpoints")
            .expect("connect")
            .contains("7555"));
        assert!(!c
            .get_json("listen/endpoints")
            .expect("listen")
            .contains("127.0.0.1:7447"));
        assert!(c.get_json("mode").expect("mode").contains("peer"));
    }

    #[test]
    fn bad_files_and_endpoints_are_errors() {
        assert!(matches!(
            load(Some(Path::new("/nonexistent.json5")), &[], &[]),
            Err(ConfigError::File { .. })
        ));
        let bad = std::env::temp_dir().join(format!("bad-zenoh-{}.json5", std::process::id()));
        std::fs::write(&bad, "{ mode: ").expect("write");
        let r = load(Some(&bad), &[], &[]);
        let _ = std::fs::remove_file(&bad);
        assert!(matches!(r, Err(ConfigError::File { .. })), "{r:?}");
        assert!(matches!(
            load(None, &["not an endpoint".into()], &[]),
            Err(ConfigError::Endpoint { .. })
        ));
    }
}
