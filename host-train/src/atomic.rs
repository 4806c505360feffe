//! Atomic file replacement: a reader sees either the old file or the complete new one,
//! never a torn write.
//!
//! The bytes go to a temporary file in the target's own directory (same filesystem, so the
//! final `rename` is atomic on POSIX), named `.<name>.tmp-<random>`: the `tempfile` crate
//! creates it exclusively (so two writers never share one) and removes it when its handle is
//! dropped unless it was persisted. The file is flushed and `sync_all`ed before the rename,
//! and the directory is synced after it (best effort; `tempfile` does not sync directories).
//! On any error, or a panic in the caller's writer, the temporary file is removed and the
//! target is left untouched.
//!
//! A command that writes several files that belong together (a dataset's arrays and metadata,
//! guesses and their report) wraps them in a [`Group`]: while one is open on a thread, each
//! write on that thread stops after its temporary file is complete and synced, and
//! [`Group::commit`] renames them all at the end. An error before the commit (a full disk,
//! Ctrl-C) removes every temporary file and leaves every target as it was, so a failed command
//! never leaves new files beside old ones of the same set.
//!
//! The parent directory must already exist: a missing one is an error
//! ([`io::ErrorKind::NotFound`]) that names it, not something created silently.
//! The new file gets the default mode (`0o666` less the umask), like [`File::create`].

use std::cell::RefCell;
use std::ffi::OsString;
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use tempfile::TempPath;

/// Buffer size of the writer handed to [`write_atomic_with`]: 1 MiB.
const BUF_BYTES: usize = 1 << 20;

/// Replaces `path` with `bytes`, atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Replaces `path` with what `write` puts into the buffered writer, atomically.
///
/// `write` need not flush; an error it returns is passed through unchanged and the target
/// is left as it was.
pub fn write_atomic_with<F>(path: &Path, write: F) -> io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> io::Result<()>,
{
    let (dir, name) = split_target(path)?;
    let mut prefix = OsString::from(".");
    prefix.push(&name);
    prefix.push(".tmp-");
    // From here on dropping `tmp` removes the file, unless it was renamed onto the target.
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).rand_bytes(8);
    // `tempfile` makes owner-only files by default; an output gets File::create's mode.
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
    let (file, tmp) = builder
        .tempfile_in(&dir)
        .map_err(|e| context(e, "creating a temporary file for", path))?
        .into_parts();

    let mut writer = BufWriter::with_capacity(BUF_BYTES, file);
    write(&mut writer)?;
    let file = writer
        .into_inner()
        .map_err(|e| context(e.into_error(), "flushing", path))?;
    file.sync_all().map_err(|e| context(e, "syncing", path))?;
    drop(file);

    // The group renames it at its commit, or removes it by dropping it.
    let ungrouped = GROUP.with(|g| match g.borrow_mut().as_mut() {
        Some(pending) => {
            pending.push(Pending {
                tmp,
                target: path.to_path_buf(),
                dir: dir.clone(),
            });
            None
        }
        None => Some(tmp),
    });
    if let Some(tmp) = ungrouped {
        tmp.persist(path)
            .map_err(|e| context(e.error, "renaming temporary file onto", path))?;
        sync_dir(&dir);
    }
    Ok(())
}

/// A complete temporary file waiting for its group's commit (removed if dropped).
struct Pending {
    tmp: TempPath,
    target: PathBuf,
    dir: PathBuf,
}

thread_local! {
    /// The files of this thread's open [`Group`], if one is open.
    static GROUP: RefCell<Option<Vec<Pending>>> = const { RefCell::new(None) };
}

/// Runs `f` with this thread's open [`Group`] (if any) set aside, so that its writes are
/// renamed at once: for scratch files that their writer reads back straight away (the tiles
/// of a figure of several panels), which are not outputs of the group.
pub fn outside_group<R>(f: impl FnOnce() -> R) -> R {
    /// Puts the group back even if `f` panics.
    struct Restore(Option<Vec<Pending>>);
    impl Drop for Restore {
        fn drop(&mut self) {
            let saved = self.0.take();
            GROUP.with(|g| *g.borrow_mut() = saved);
        }
    }
    let _restore = Restore(GROUP.with(|g| g.borrow_mut().take()));
    f()
}

/// Files written together: see the module docs. Opened with [`Group::begin`]; dropped without
/// [`Group::commit`], it removes the files written since and changes no target. A group opened
/// while another is open on the same thread joins it (the outer one commits).
#[must_use = "a group that is not committed writes nothing"]
pub struct Group {
    outer: bool,
}

impl Group {
    /// Opens a group on this thread.
    pub fn begin() -> Group {
        let nested = GROUP.with(|g| {
            let mut g = g.borrow_mut();
            if g.is_some() {
                true
            } else {
                *g = Some(Vec::new());
                false
            }
        });
        Group { outer: !nested }
    }

    /// Renames every file written since [`Group::begin`] onto its target, in order, and syncs
    /// their folders. Returns the first error (the files after it are removed).
    pub fn commit(self) -> io::Result<()> {
        if !self.outer {
            return Ok(());
        }
        let pending = GROUP.with(|g| g.borrow_mut().take()).unwrap_or_default();
        // Dropping a pending file removes it: the rest after a failed rename, and the failed
        // one (its `PathPersistError` hands it back).
        for p in pending {
            p.tmp
                .persist(&p.target)
                .map_err(|e| context(e.error, "renaming temporary file onto", &p.target))?;
            sync_dir(&p.dir);
        }
        Ok(())
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        if self.outer {
            // Committed groups have taken their list already; otherwise dropping the list
            // removes every file of it and renames nothing.
            drop(GROUP.with(|g| g.borrow_mut().take()));
        }
    }
}

/// Checks now what [`write_atomic`] checks first: `path` has a file name and its parent is an
/// existing directory. Commands call it before long work, so that a bad output path fails
/// at once rather than after the work.
pub fn check_target(path: &Path) -> io::Result<()> {
    split_target(path).map(|_| ())
}

/// Splits `path` into its directory (checked to exist) and file name.
fn split_target(path: &Path) -> io::Result<(PathBuf, OsString)> {
    let name = path.file_name().ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{}: not a file path (no file name)", path.display()),
        )
    })?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    match fs::metadata(&dir) {
        Ok(m) if m.is_dir() => Ok((dir, name.to_os_string())),
        Ok(_) => Err(io::Error::new(
            io::ErrorKind::NotADirectory,
            format!(
                "cannot write {}: parent {} is not a directory",
                path.display(),
                dir.display()
            ),
        )),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Err(io::Error::new(
            io::ErrorKind::NotFound,
            format!(
                "cannot write {}: parent directory {} does not exist (it is not created)",
                path.display(),
                dir.display()
            ),
        )),
        Err(e) => Err(context(e, "reading parent directory of", path)),
    }
}

/// Makes the rename durable. Best effort: some filesystems refuse to sync a directory, and
/// by now the data itself is synced and in place.
fn sync_dir(dir: &Path) {
    #[cfg(unix)]
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    #[cfg(not(unix))]
    let _ = dir;
}

/// Adds what was being done, and to which path, to an error; keeps its kind.
fn context(e: io::Error, doing: &str, path: &Path) -> io::Error {
    io::Error::new(e.kind(), format!("{doing} {}: {e}", path.display()))
}

/// Helpers for the tests of this crate's file-writing modules.
#[cfg(test)]
pub(crate) mod testutil {
    use super::*;

    /// A fresh, empty directory under the system temp dir, unique to this call (the test
    /// removes it).
    pub(crate) fn scratch_dir(tag: &str) -> PathBuf {
        tempfile::Builder::new()
            .prefix(&format!("traj-test-{tag}-"))
            .tempdir()
            .unwrap()
            .keep()
    }
}

#[cfg(test)]
mod tests {
    use super::testutil::scratch_dir;
    use super::*;

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_group_renames_its_files_only_at_the_commit() {
        let d = scratch_dir("group");
        let (a, b) = (d.join("a.bin"), d.join("b.bin"));
        fs::write(&a, b"old a").unwrap();
        fs::write(&b, b"old b").unwrap();
        let group = Group::begin();
        write_atomic(&a, b"new a").unwrap();
        assert_eq!(fs::read(&a).unwrap(), b"old a", "renamed before the commit");
        let inner = Group::begin(); // joins the outer group
        write_atomic(&b, b"new b").unwrap();
        inner.commit().unwrap();
        assert_eq!(fs::read(&b).unwrap(), b"old b", "the inner group committed");
        group.commit().unwrap();
        assert_eq!(
            (fs::read(&a).unwrap(), fs::read(&b).unwrap()),
            (b"new a".to_vec(), b"new b".to_vec())
        );
        assert_eq!(entries(&d), ["a.bin", "b.bin"]);
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn writes_outside_the_group_are_immediate_and_the_group_survives() {
        let d = scratch_dir("group-outside");
        let (a, tile) = (d.join("a.bin"), d.join("tile.bin"));
        let group = Group::begin();
        write_atomic(&a, b"grouped").unwrap();
        outside_group(|| write_atomic(&tile, b"scratch")).unwrap();
        assert_eq!(fs::read(&tile).unwrap(), b"scratch");
        assert!(!a.exists(), "the grouped file was renamed early");
        group.commit().unwrap();
        assert_eq!(fs::read(&a).unwrap(), b"grouped");
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn a_failure_in_a_group_changes_no_file_of_it() {
        let d = scratch_dir("group-fail");
        let (a, b) = (d.join("a.bin"), d.join("b.bin"));
        fs::write(&a, b"old a").unwrap();
        fs::write(&b, b"old b").unwrap();
        let result = (|| -> io::Result<()> {
            let group = Group::begin();
            write_atomic(&a, b"new a")?;
            write_atomic_with(&b, |_| Err(io::Error::other("disk full")))?;
            group.commit()
        })();
        assert!(result.is_err());
        assert_eq!(
            (fs::read(&a).unwrap(), fs::read(&b).unwrap()),
            (b"old a".to_vec(), b"old b".to_vec())
        );
        assert_eq!(entries(&d), ["a.bin", "b.bin"], "temporary files left");
        // The group is closed: a later write is immediate again.
        write_atomic(&a, b"later").unwrap();
        assert_eq!(fs::read(&a).unwrap(), b"later");
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn writes_new_file_and_leaves_no_temp() {
        let d = scratch_dir("new");
        let p = d.join("a.bin");
        write_atomic(&p, b"hello").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"hello");
        assert_eq!(entries(&d), ["a.bin"]);
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn replaces_existing_file() {
        let d = scratch_dir("replace");
        let p = d.join("a.bin");
        fs::write(&p, b"old contents, longer than the new").unwrap();
        write_atomic(&p, b"new").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"new");
        assert_eq!(entries(&d), ["a.bin"]);
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn streaming_writer_error_keeps_old_file_and_removes_temp() {
        let d = scratch_dir("err");
        let p = d.join("a.bin");
        fs::write(&p, b"old").unwrap();
        let err = write_atomic_with(&p, |w| {
            w.write_all(&[7u8; 3 * BUF_BYTES])?; // past the buffer: really on disk
            Err(io::Error::other("encoder gave up"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "encoder gave up");
        assert_eq!(fs::read(&p).unwrap(), b"old");
        assert_eq!(entries(&d), ["a.bin"]);
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn panic_in_writer_removes_temp() {
        let d = scratch_dir("panic");
        let p = d.join("a.bin");
        let r = std::panic::catch_unwind(|| {
            let _ = write_atomic_with(&p, |w| {
                w.write_all(b"partial")?;
                panic!("boom");
            });
        });
        assert!(r.is_err());
        assert!(entries(&d).is_empty());
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn streaming_writes_many_chunks() {
        let d = scratch_dir("stream");
        let p = d.join("big.bin");
        write_atomic_with(&p, |w| {
            for i in 0..1000u32 {
                w.write_all(&i.to_le_bytes())?;
            }
            Ok(())
        })
        .unwrap();
        let b = fs::read(&p).unwrap();
        assert_eq!(b.len(), 4000);
        assert_eq!(&b[3996..], &999u32.to_le_bytes());
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn missing_parent_is_a_clear_error() {
        let d = scratch_dir("noparent");
        let p = d.join("missing").join("a.bin");
        let err = write_atomic(&p, b"x").unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::NotFound);
        assert!(err.to_string().contains("does not exist"), "{err}");
        assert!(!d.join("missing").exists());
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn parent_that_is_a_file_is_an_error() {
        let d = scratch_dir("fileparent");
        fs::write(d.join("f"), b"").unwrap();
        let err = write_atomic(&d.join("f").join("a.bin"), b"x").unwrap_err();
        assert!(err.to_string().contains("not a directory"), "{err}");
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn path_without_file_name_is_rejected() {
        let err = write_atomic(Path::new("/"), b"x").unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    }

    #[cfg(unix)]
    #[test]
    fn the_file_gets_the_mode_file_create_gives() {
        use std::os::unix::fs::PermissionsExt;
        let d = scratch_dir("mode");
        File::create(d.join("plain")).unwrap();
        write_atomic(&d.join("atomic"), b"x").unwrap();
        let mode = |name: &str| fs::metadata(d.join(name)).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode("atomic"), mode("plain"));
        fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn temp_names_are_unique_and_hidden() {
        // Two pending writes of one target in an open group: two hidden temporary files
        // beside it, removed when the group is dropped uncommitted.
        let d = scratch_dir("tempnames");
        let group = Group::begin();
        write_atomic(&d.join("f.npy"), b"1").unwrap();
        write_atomic(&d.join("f.npy"), b"2").unwrap();
        let names = entries(&d);
        assert_eq!(names.len(), 2, "{names:?}");
        assert_ne!(names[0], names[1]);
        assert!(names.iter().all(|n| n.starts_with(".f.npy.tmp-")), "{names:?}");
        drop(group);
        assert!(entries(&d).is_empty());
        fs::remove_dir_all(d).unwrap();
    }
}
