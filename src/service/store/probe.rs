//! Whether the store's file system has turned read-only: a probe file of this process's
//! own beside the database.

use std::path::Path;

/// Whether the file system of the store at `path` refuses writes as read-only (`EROFS`):
/// asked by creating, and removing, a file of this process's own beside it, under a name
/// new to each call ([`probe_name`]).
pub(super) fn read_only_at(path: &Path) -> bool {
    read_only_probe(|| probe_name(path))
}

/// A name beside `path` no probe had before: `<db>.probe-<pid>-<count>-<ns>`. The pid
/// alone is not enough: a probe left by a crash (a container's process has the same pid
/// at every start) would make `create_new` fail with `EEXIST`, which a read-only file
/// system answers before `EROFS`, and the store read as full for good.
fn probe_name(path: &Path) -> std::path::PathBuf {
    static COUNT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let mut probe = path.as_os_str().to_owned();
    probe.push(format!(".probe-{}-{n}-{ns}", std::process::id()));
    probe.into()
}

/// [`read_only_at`] over the names `next` gives: a name already taken (`AlreadyExists`)
/// is tried again with the next, a few times.
fn read_only_probe(mut next: impl FnMut() -> std::path::PathBuf) -> bool {
    for _ in 0..8 {
        let probe = next();
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&probe)
        {
            Ok(_) => {
                let _ = std::fs::remove_file(&probe);
                return false;
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return e.kind() == std::io::ErrorKind::ReadOnlyFilesystem,
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_probe_name_taken_is_tried_again_with_a_new_one() {
        let dir = std::env::temp_dir().join(format!("flexid-store-probe-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("s.db");
        // Every call its own name, none the bare pid's.
        let (a, b) = (probe_name(&db), probe_name(&db));
        assert_ne!(a, b);
        let pid = format!("s.db.probe-{}", std::process::id());
        assert_ne!(a.file_name().unwrap().to_str().unwrap(), pid);
        // A leftover under the first name: the second is tried, and removed.
        let leftover = dir.join("leftover");
        std::fs::write(&leftover, b"").unwrap();
        let fresh = dir.join("fresh");
        let mut names = vec![fresh.clone(), leftover.clone()];
        let mut tried = 0;
        assert!(!read_only_probe(|| {
            tried += 1;
            names.pop().unwrap()
        }));
        assert_eq!(tried, 2);
        assert!(leftover.exists() && !fresh.exists());
        // A writable directory is not read-only, a leftover of the old name beside it.
        std::fs::write(dir.join(pid), b"").unwrap();
        assert!(!read_only_at(&db));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
