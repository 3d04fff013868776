//! Directories and files only their owner can read: what a run leaves on disk (the run
//! directory, its recording, the viewer's `.rrd`, run.json, the model file, the launcher log,
//! the study's tables and figures) holds the lab's data and is nobody else's business.
//!
//! Two means, because neither covers everything alone:
//!
//! - [`restrict_umask`] sets the process umask to [`UMASK`] (`0o077`); every frsba binary calls
//!   it first thing, and the services inherit it from `frsba up`. It reaches what third-party
//!   code creates with the usual `0o666`/`0o777`: iceoryx2's directories and sockets, the CSV
//!   writer's files.
//! - [`create_dir_all`], [`create_file`] and [`write`] give the modes explicitly, so a library
//!   function is private whoever calls it (a test, another program with its own umask). A file
//!   that a library opens by path itself (Rerun's `.rrd`, plotters' PNG) is made first with
//!   [`create_file`]: their `File::create` truncates it and keeps its mode.
//!
//! What neither can reach: a mode set explicitly with `fchmod` after creation, as iceoryx2 does
//! for its per-domain node counter in /dev/shm (`0o666`); see `frsba_wire::domain` and
//! `docs/security.md`. Existing directories keep their mode: a directory the user named and made
//! is the user's choice.

use std::fs::{DirBuilder, File, OpenOptions, Permissions};
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::Path;

/// Mode of every directory frsba creates: owner only.
pub const DIR_MODE: u32 = 0o700;
/// Mode of every file frsba creates: owner read/write.
pub const FILE_MODE: u32 = 0o600;
/// The process umask [`restrict_umask`] sets: no group or other bits on anything created.
pub const UMASK: u32 = 0o077;

/// Set the process umask to [`UMASK`]; returns the previous one. Call it before any file,
/// directory, thread or child process is made (children and threads inherit it).
pub fn restrict_umask() -> u32 {
    rustix::process::umask(rustix::fs::Mode::from_raw_mode(UMASK)).as_raw_mode()
}

/// `std::fs::create_dir_all`, every directory it creates [`DIR_MODE`] (existing ones keep
/// theirs).
pub fn create_dir_all(path: &Path) -> std::io::Result<()> {
    DirBuilder::new()
        .recursive(true)
        .mode(DIR_MODE)
        .create(path)
}

/// Create or truncate `path` for writing with [`FILE_MODE`]; a file that existed with a wider
/// mode is narrowed to it (the mode of `open` applies only to a new file).
pub fn create_file(path: &Path) -> std::io::Result<File> {
    let file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(FILE_MODE)
        .open(path)?;
    if file.metadata()?.permissions().mode() & 0o777 != FILE_MODE {
        file.set_permissions(Permissions::from_mode(FILE_MODE))?;
    }
    Ok(file)
}

/// `std::fs::write` through [`create_file`].
pub fn write(path: &Path, contents: impl AsRef<[u8]>) -> std::io::Result<()> {
    create_file(path)?.write_all(contents.as_ref())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(path: &Path) -> u32 {
        std::fs::metadata(path).unwrap().permissions().mode() & 0o777
    }

    fn scratch(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("frsba-private-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn made_directories_and_files_are_the_owners_alone() {
        let root = scratch("made");
        let run = root.join("runs").join("stamp");
        create_dir_all(&run).unwrap();
        assert_eq!(mode(&root), DIR_MODE);
        assert_eq!(mode(&root.join("runs")), DIR_MODE);
        assert_eq!(mode(&run), DIR_MODE);
        write(&run.join("run.json"), "{}").unwrap();
        assert_eq!(mode(&run.join("run.json")), FILE_MODE);
        assert_eq!(std::fs::read_to_string(run.join("run.json")).unwrap(), "{}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_wider_file_is_narrowed_and_a_later_file_create_keeps_the_mode() {
        let root = scratch("narrow");
        create_dir_all(&root).unwrap();
        let path = root.join("viewer.rrd");
        std::fs::write(&path, "old").unwrap();
        std::fs::set_permissions(&path, Permissions::from_mode(0o644)).unwrap();
        drop(create_file(&path).unwrap());
        assert_eq!(mode(&path), FILE_MODE);
        assert_eq!(std::fs::read(&path).unwrap(), b"");
        // What a library opening the file by path does (Rerun's FileSink, plotters).
        std::fs::File::create(&path).unwrap();
        assert_eq!(mode(&path), FILE_MODE);
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn the_umask_makes_what_others_create_private() {
        let root = scratch("umask");
        create_dir_all(&root).unwrap();
        // From the widest umask, so the test does not pass on the caller's own.
        let before = rustix::process::umask(rustix::fs::Mode::empty()).as_raw_mode();
        assert_eq!(restrict_umask(), 0);
        std::fs::File::create(root.join("plain")).unwrap();
        std::fs::create_dir(root.join("dir")).unwrap();
        // Put the test process's umask back (tests of this binary run in threads).
        rustix::process::umask(rustix::fs::Mode::from_raw_mode(before));
        assert_eq!(mode(&root.join("plain")), FILE_MODE);
        assert_eq!(mode(&root.join("dir")), DIR_MODE);
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn an_existing_directory_keeps_its_mode() {
        let root = scratch("existing");
        std::fs::create_dir(&root).unwrap();
        std::fs::set_permissions(&root, Permissions::from_mode(0o755)).unwrap();
        create_dir_all(&root).unwrap();
        assert_eq!(mode(&root), 0o755);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
