//! The one check every FTP path goes through before a store sees it: relative to the root,
//! no way out of it.
//!
//! A client's path is taken up to its first NUL (as PX4's C strings end there) and read as
//! relative to the FTP root whether or not it starts with `/` (PX4 prefixes its root the same
//! way: `/` is the root, `/log` is `ROOT/log`). Empty and `.` components are dropped. Refused:
//! a `..` component anywhere, a backslash (a Windows separator that a host might honour),
//! bytes that are not UTF-8, and control characters.

use super::MAX_DATA;
use heapless::String;

/// A path relative to the FTP root: `/`-separated names, none of them empty, `.` or `..`;
/// `""` is the root.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FtpPath(String<MAX_DATA>);

impl FtpPath {
    pub fn as_str(&self) -> &str {
        self.0.as_str()
    }

    pub fn is_root(&self) -> bool {
        self.0.is_empty()
    }

    /// The names from the root down.
    pub fn components(&self) -> impl Iterator<Item = &str> {
        self.0.split('/').filter(|c| !c.is_empty())
    }
}

/// Why a path was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathRefused {
    /// A `..` component: it could climb out of the root.
    ParentComponent,
    /// A backslash, a control character or bytes that are not UTF-8.
    BadCharacter,
}

/// `raw` (a request's data, up to its first NUL) as a root-relative [`FtpPath`].
pub fn normalize(raw: &[u8]) -> Result<FtpPath, PathRefused> {
    let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
    let text = core::str::from_utf8(&raw[..end]).map_err(|_| PathRefused::BadCharacter)?;
    if text.chars().any(|c| c == '\\' || c.is_control()) {
        return Err(PathRefused::BadCharacter);
    }
    let mut out = String::new();
    for c in text.split('/') {
        match c {
            "" | "." => {}
            ".." => return Err(PathRefused::ParentComponent),
            name => {
                if !out.is_empty() {
                    // Cannot overflow: the output is never longer than the input (<= MAX_DATA).
                    let _ = out.push('/');
                }
                let _ = out.push_str(name);
            }
        }
    }
    Ok(FtpPath(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(raw: &str) -> String<MAX_DATA> {
        normalize(raw.as_bytes()).unwrap().0
    }

    #[test]
    fn paths_are_read_relative_to_the_root() {
        assert_eq!(ok("/"), "");
        assert_eq!(ok(""), "");
        assert_eq!(ok("/log"), "log");
        assert_eq!(ok("log/2026-12-24/"), "log/2026-12-24");
        assert_eq!(ok("//log/./x.ulg"), "log/x.ulg");
        assert_eq!(
            ok("/etc/passwd"),
            "etc/passwd",
            "inside the root, not the host's"
        );
        // A NUL ends the path, as in PX4's C strings (RENAME's second path follows it).
        assert_eq!(
            normalize(b"log\0../../etc").unwrap().as_str(),
            "log",
            "what follows a NUL is not part of the path"
        );
        assert_eq!(ok("...").as_str(), "...", "three dots is a name");
    }

    #[test]
    fn every_way_up_is_refused() {
        for p in [
            "..",
            "/..",
            "../etc/passwd",
            "/../../etc/passwd",
            "log/../../x",
            "log/..",
            "./..",
        ] {
            assert_eq!(
                normalize(p.as_bytes()),
                Err(PathRefused::ParentComponent),
                "{p}"
            );
        }
        for p in ["..\\..\\x", "log\\x", "a\nb", "a\x7fb"] {
            assert_eq!(
                normalize(p.as_bytes()),
                Err(PathRefused::BadCharacter),
                "{p}"
            );
        }
        assert_eq!(normalize(b"\xff\xfe"), Err(PathRefused::BadCharacter));
    }
}
