//! The FMU's resources directory as the importer names it: FMI 2 passes a URI
//! (`fmuResourceLocation`, RFC 3986 `file:` URIs with percent-encoding), FMI 3 a native path.
//! Without a usable one the model falls back to the URDF built into the binary (`model.rs`).

use std::path::PathBuf;

/// The directory a FMI 2 `fmuResourceLocation` names, or why it names none. Accepts
/// `file:///abs/dir`, `file://localhost/abs/dir` and `file:/abs/dir`, percent-decoded; on
/// Windows `file:///C:/dir` is `C:\dir` ([`uri_path`]).
pub fn from_file_uri(uri: &str) -> Result<PathBuf, String> {
    uri_path(uri, cfg!(windows)).map(PathBuf::from)
}

/// The path of a local `file:` URI as text, for Windows (`windows`: RFC 8089's
/// `file:///C:/a%20b/` is `C:\a b\`, its separators turned into backslashes) or for POSIX.
pub fn uri_path(uri: &str, windows: bool) -> Result<String, String> {
    let rest = uri
        .strip_prefix("file:")
        .ok_or_else(|| format!("expected a file: URI, received {uri:?}"))?;
    let path = if let Some(authority_path) = rest.strip_prefix("//") {
        let slash = authority_path
            .find('/')
            .ok_or_else(|| format!("expected a path after the authority in {uri:?}"))?;
        let (host, path) = authority_path.split_at(slash);
        if !(host.is_empty() || host.eq_ignore_ascii_case("localhost")) {
            return Err(format!(
                "expected a local file: URI, received host {host:?} in {uri:?}"
            ));
        }
        path
    } else {
        rest
    };
    if !path.starts_with('/') {
        return Err(format!("expected an absolute path in {uri:?}"));
    }
    let decoded = percent_decode(path)?;
    if !windows {
        return Ok(decoded);
    }
    // "/C:/dir" → "C:\dir"; a path without a drive letter stays rooted on the current drive.
    let b = decoded.as_bytes();
    let drive = b.len() >= 3 && b[1].is_ascii_alphabetic() && (b[2] == b':' || b[2] == b'|');
    let path = if drive {
        format!("{}:{}", &decoded[1..2], &decoded[3..])
    } else {
        decoded
    };
    Ok(path.replace('/', "\\"))
}

fn percent_decode(s: &str) -> Result<String, String> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = bytes
                .get(i + 1..i + 3)
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| format!("bad percent-encoding at byte {i} of {s:?}"))?;
            out.push(hex);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| format!("{s:?} decodes to invalid UTF-8"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_uris_of_every_accepted_shape() {
        for uri in [
            "file:///tmp/a%20b/resources/",
            "file://localhost/tmp/a%20b/resources/",
            "file:/tmp/a%20b/resources/",
        ] {
            assert_eq!(
                from_file_uri(uri).unwrap(),
                PathBuf::from("/tmp/a b/resources/"),
                "{uri}"
            );
        }
    }

    /// Issue 9, item 10: `file:///C:/...` was decoded to "/C:/...", which Windows cannot open.
    #[test]
    fn windows_file_uris_decode_to_drive_paths() {
        for (uri, path) in [
            (
                "file:///C:/Program%20Files/fmu/resources/",
                r"C:\Program Files\fmu\resources\",
            ),
            ("file://localhost/d:/r", r"d:\r"),
            ("file:/C:/r/", r"C:\r\"),
            ("file:///C|/r", r"C:\r"),
            ("file:///tmp/r", r"\tmp\r"),
        ] {
            assert_eq!(uri_path(uri, true).unwrap(), path, "{uri}");
        }
        assert_eq!(
            uri_path("file:///C:/r", false).unwrap(),
            "/C:/r",
            "POSIX keeps the path"
        );
    }

    #[test]
    fn what_is_not_a_local_file_uri_is_refused_with_the_reason() {
        for (uri, says) in [
            ("http://x/y", "file: URI"),
            ("file://server/share", "host"),
            ("file:relative", "absolute"),
            ("file:///a%zz", "percent"),
            ("file:///a%ff", "UTF-8"),
            ("file://host", "path after"),
        ] {
            let e = from_file_uri(uri).unwrap_err();
            assert!(e.contains(says), "{uri}: {e}");
        }
    }
}
