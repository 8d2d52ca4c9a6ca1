//! Link keys of the dcm wire protocol v2 (`docs/PROTOCOL.md` section 2.2).
//!
//! * One key per robot id, 32 bytes from the operating system's RNG ([`generate`]), stored as
//!   one line of 64 hex digits in `<dir>/robot-<id>.key` ([`key_path`], [`write_key`],
//!   [`provision`]).
//! * [`load_key`] refuses a key file that has any group or other permission bit (anything but
//!   mode `0600` / `0400`) or that is not owned by the running user, so a key readable by others
//!   is never used.
//! * [`next_session`]: a sender's session (boot counter), `max(stored + 1, Unix seconds)`,
//!   persisted before use, so every run of a sender has a higher session than the one before.

#![warn(missing_docs)]

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use dcm_wire::{KEY_LEN, LinkKey};

/// Errors of generating, writing and loading keys and session counters.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The key file is readable or writable by group or others.
    #[error(
        "{path}: mode {mode:04o} gives group/other access; a key file must be mode 0600 (chmod 600 {path})"
    )]
    Permissions {
        /// The key file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// The key file is owned by another user than the one running.
    #[error("{path}: owned by uid {owner}, not by the running user (uid {me})")]
    Owner {
        /// The key file.
        path: PathBuf,
        /// The file's owner.
        owner: u32,
        /// The running (effective) user.
        me: u32,
    },
    /// The key file is not one line of 64 hexadecimal digits.
    #[error("{path}: not a key (expected one line of 64 hex digits)")]
    Format {
        /// The key file.
        path: PathBuf,
    },
    /// The operating system's random number generator failed.
    #[error("the OS random number generator failed: {0}")]
    Rng(String),
    /// The key file exists and overwriting was not asked for.
    #[error("{path}: exists (use --force to replace it)")]
    Exists {
        /// The key file.
        path: PathBuf,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> KeyError + '_ {
    move |source| KeyError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The key file of robot `id` in `dir`: `<dir>/robot-<id>.key`.
pub fn key_path(dir: &Path, id: u16) -> PathBuf {
    dir.join(format!("robot-{id}.key"))
}

/// The operator's key file in `dir`: `<dir>/operator.key` (signs task requests over Zenoh,
/// `dcm-gateway remote --operator-key`).
pub fn operator_key_path(dir: &Path) -> PathBuf {
    dir.join("operator.key")
}

/// Writes a fresh operator key (mode 0600) to `path`, creating its folder (mode 0700 when
/// new); refuses to replace an existing key unless `overwrite`.
pub fn provision_operator(path: &Path, overwrite: bool) -> Result<(), KeyError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && !dir.exists()
    {
        fs::create_dir_all(dir).map_err(io(dir))?;
        fs::set_permissions(dir, fs::Permissions::from_mode(0o700)).map_err(io(dir))?;
    }
    write_key(path, &generate()?, overwrite)
}

/// 32 fresh key bytes from the operating system's RNG (`getrandom`).
pub fn generate() -> Result<[u8; KEY_LEN], KeyError> {
    let mut key = [0u8; KEY_LEN];
    getrandom::fill(&mut key).map_err(|e| KeyError::Rng(e.to_string()))?;
    Ok(key)
}

/// The key as one line of lowercase hex.
pub fn to_hex(key: &[u8; KEY_LEN]) -> String {
    let mut s: String = key.iter().map(|b| format!("{b:02x}")).collect();
    s.push('\n');
    s
}

/// Parses one line of 64 hex digits (surrounding whitespace allowed).
pub fn parse_hex(text: &str) -> Option<[u8; KEY_LEN]> {
    let t = text.trim();
    if t.len() != 2 * KEY_LEN || !t.is_ascii() {
        return None;
    }
    let mut key = [0u8; KEY_LEN];
    for (i, b) in key.iter_mut().enumerate() {
        *b = u8::from_str_radix(t.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(key)
}

/// Writes `key` to `path`, created with mode 0600. Refuses to replace an existing file unless
/// `overwrite`.
pub fn write_key(path: &Path, key: &[u8; KEY_LEN], overwrite: bool) -> Result<(), KeyError> {
    if path.exists() && !overwrite {
        return Err(KeyError::Exists {
            path: path.to_path_buf(),
        });
    }
    write_private(path, to_hex(key).as_bytes())
}

/// Writes `bytes` to `path` through a temporary file created mode 0600, then renamed into place.
fn write_private(path: &Path, bytes: &[u8]) -> Result<(), KeyError> {
    let tmp = path.with_extension("tmp");
    let _ = fs::remove_file(&tmp);
    let mut f = OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&tmp)
        .map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    fs::rename(&tmp, path).map_err(io(path))
}

/// The running process's effective user id.
pub fn effective_uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Checks that `path` is owned by the running user and has no group/other permission bit.
pub fn check_private(path: &Path) -> Result<(), KeyError> {
    let meta = fs::metadata(path).map_err(io(path))?;
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(KeyError::Permissions {
            path: path.to_path_buf(),
            mode,
        });
    }
    let me = effective_uid();
    if meta.uid() != me {
        return Err(KeyError::Owner {
            path: path.to_path_buf(),
            owner: meta.uid(),
            me,
        });
    }
    Ok(())
}

/// Loads a key file's bytes after [`check_private`].
pub fn load_key_bytes(path: &Path) -> Result<[u8; KEY_LEN], KeyError> {
    check_private(path)?;
    let text = fs::read_to_string(path).map_err(io(path))?;
    parse_hex(&text).ok_or_else(|| KeyError::Format {
        path: path.to_path_buf(),
    })
}

/// Loads a key file (see [`load_key_bytes`]).
pub fn load_key(path: &Path) -> Result<LinkKey, KeyError> {
    load_key_bytes(path).map(|b| LinkKey::from_bytes(&b))
}

/// Loads the key of every id in `ids` from `dir`, in order.
pub fn load_dir(dir: &Path, ids: &[u16]) -> Result<Vec<LinkKey>, KeyError> {
    ids.iter().map(|&id| load_key(&key_path(dir, id))).collect()
}

/// Creates `dir` (mode 0700) and a fresh key for every id in `ids` that has none (every id if
/// `overwrite`). Returns the files written.
pub fn provision(dir: &Path, ids: &[u16], overwrite: bool) -> Result<Vec<PathBuf>, KeyError> {
    fs::create_dir_all(dir).map_err(io(dir))?;
    fs::set_permissions(dir, fs::Permissions::from_mode(0o700)).map_err(io(dir))?;
    let mut written = vec![];
    for &id in ids {
        let path = key_path(dir, id);
        if path.exists() && !overwrite {
            continue;
        }
        write_key(&path, &generate()?, true)?;
        written.push(path);
    }
    Ok(written)
}

/// The key folder of a site: `key_dir`, or `<state_dir>/keys`.
#[cfg(feature = "site")]
pub fn site_key_dir(site: &dcm_config::Site) -> PathBuf {
    site.config
        .key_dir
        .clone()
        .unwrap_or_else(|| site.config.state_dir.join("keys"))
}

/// The next session (boot counter) of a sender whose counter is kept in `path`:
/// `max(stored + 1, Unix time in seconds)`, written back (mode 0600) before it is returned, so
/// no two runs share a session. A missing file counts as stored 0.
pub fn next_session(path: &Path) -> Result<u32, KeyError> {
    let stored = match fs::read_to_string(path) {
        Ok(t) => t.trim().parse::<u32>().ok(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(io(path)(e)),
    };
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u32::try_from(d.as_secs()).unwrap_or(u32::MAX))
        .unwrap_or(0);
    let session = stored.map_or(now, |s| s.saturating_add(1).max(now));
    write_private(path, format!("{session}\n").as_bytes())?;
    Ok(session)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dcm-keys-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn mode_0644_is_refused_and_0600_accepted() {
        let d = tmp("mode");
        let p = key_path(&d, 3);
        write_key(&p, &[7u8; KEY_LEN], false).unwrap();
        assert_eq!(
            fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o600
        );
        assert_eq!(load_key_bytes(&p).unwrap(), [7u8; KEY_LEN]);
        for bad in [0o644, 0o640, 0o604, 0o660, 0o666] {
            fs::set_permissions(&p, fs::Permissions::from_mode(bad)).unwrap();
            assert!(
                matches!(load_key(&p), Err(KeyError::Permissions { mode, .. }) if mode == bad),
                "{bad:o}"
            );
        }
        fs::set_permissions(&p, fs::Permissions::from_mode(0o600)).unwrap();
        assert!(load_key(&p).is_ok());
        fs::set_permissions(&p, fs::Permissions::from_mode(0o400)).unwrap();
        assert!(load_key(&p).is_ok());
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_file_of_another_user_is_refused() {
        let d = tmp("owner");
        let p = key_path(&d, 1);
        write_key(&p, &[1u8; KEY_LEN], false).unwrap();
        // Only root can give a file away; elsewhere this test has nothing to check.
        if effective_uid() == 0 {
            std::os::unix::fs::chown(&p, Some(12345), None).unwrap();
            assert!(matches!(
                load_key(&p),
                Err(KeyError::Owner { owner: 12345, .. })
            ));
        }
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn provision_generates_distinct_keys_and_keeps_existing_ones() {
        let d = tmp("prov").join("keys");
        let written = provision(&d, &[0, 1, 2], false).unwrap();
        assert_eq!(written.len(), 3);
        let keys: Vec<_> = [0, 1, 2]
            .iter()
            .map(|&i| load_key_bytes(&key_path(&d, i)).unwrap())
            .collect();
        assert!(keys[0] != keys[1] && keys[1] != keys[2] && keys[0] != [0u8; KEY_LEN]);
        assert_eq!(
            fs::metadata(&d).unwrap().permissions().mode() & 0o777,
            0o700
        );
        assert!(provision(&d, &[0, 1, 2, 3], false).unwrap().len() == 1);
        assert_eq!(load_key_bytes(&key_path(&d, 0)).unwrap(), keys[0]);
        assert!(matches!(
            write_key(&key_path(&d, 0), &[0u8; KEY_LEN], false),
            Err(KeyError::Exists { .. })
        ));
        assert_eq!(load_dir(&d, &[0, 1, 2, 3]).unwrap().len(), 4);
        fs::remove_dir_all(d.parent().unwrap()).unwrap();
    }

    #[test]
    fn the_operator_key_is_private_and_kept() {
        let d = tmp("operator").join("keys");
        let p = operator_key_path(&d);
        provision_operator(&p, false).unwrap();
        assert_eq!(
            fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o600
        );
        let k = load_key_bytes(&p).unwrap();
        assert_ne!(k, [0u8; KEY_LEN]);
        assert!(matches!(
            provision_operator(&p, false),
            Err(KeyError::Exists { .. })
        ));
        assert_eq!(load_key_bytes(&p).unwrap(), k);
        provision_operator(&p, true).unwrap();
        assert_ne!(load_key_bytes(&p).unwrap(), k);
        fs::remove_dir_all(d.parent().unwrap()).unwrap();
    }

    #[test]
    fn bad_key_text_is_refused() {
        assert_eq!(parse_hex(&to_hex(&[0xAB; KEY_LEN])), Some([0xAB; KEY_LEN]));
        assert_eq!(parse_hex("abcd"), None);
        assert_eq!(parse_hex(&"zz".repeat(32)), None);
        assert_eq!(parse_hex(&"é".repeat(32)), None);
    }

    #[test]
    fn sessions_always_grow() {
        let d = tmp("session");
        let p = d.join("x.session");
        let a = next_session(&p).unwrap();
        let b = next_session(&p).unwrap();
        let c = next_session(&p).unwrap();
        assert!(a < b && b < c, "{a} {b} {c}");
        fs::write(&p, format!("{}\n", u32::MAX - 1)).unwrap();
        assert_eq!(next_session(&p).unwrap(), u32::MAX);
        fs::remove_dir_all(&d).unwrap();
    }
}
