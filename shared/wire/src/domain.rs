//! iceoryx2 domains made for one run, and their files in /dev/shm.
//!
//! A domain is the iceoryx2 prefix every file of its nodes and services starts with (see
//! [`Bus`](crate::Bus)). Runs, benchmarks and tests each make their own, so they never meet; the
//! owner of one removes its files when it is done, so nothing piles up in /dev/shm.

/// A unique iceoryx2 domain for one run of this process: `frsba_<tag>_<pid>_<nanos>`.
pub fn unique_domain(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    // Fixed width, so no domain's name is the beginning of another's (their files in /dev/shm
    // are found by that beginning).
    format!("frsba_{tag}_{}_{nanos:09}", std::process::id())
}

/// A domain made for one run of this process, and its files in /dev/shm: dropping it removes
/// every one of them, iceoryx2's per-domain management file (`…global_mgmt`, the domain's node
/// counter) included, which iceoryx2 itself keeps for the domain's next user. Only the domain's
/// owner holds one, and it declares it before the bus and the services that use it, so it is
/// dropped after them: when it goes, no process of the domain is left.
#[derive(Debug)]
pub struct OwnedDomain {
    name: String,
}

impl OwnedDomain {
    /// A fresh domain, named as [`unique_domain`] names it.
    pub fn new(tag: &str) -> Self {
        Self {
            name: unique_domain(tag),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }
}

impl Drop for OwnedDomain {
    fn drop(&mut self) {
        remove_domain(&self.name);
    }
}

/// Remove every file of `domain` in /dev/shm, iceoryx2's management file included: what an
/// [`OwnedDomain`] does when dropped, for a domain whose owner died before it could. Only when
/// no process of the domain is left. Returns how many were removed.
pub fn remove_domain(domain: &str) -> usize {
    remove_files(domain, Files::All)
}

/// Remove what processes of `domain` killed without cleanup left in /dev/shm (iceoryx2's small
/// per-domain management file stays: the domain's other processes still count on it). Returns
/// how many were removed.
pub fn remove_domain_leftovers(domain: &str) -> usize {
    remove_files(domain, Files::ButManagement)
}

/// Narrow iceoryx2's management file of `domain` in /dev/shm (its node counter) to `0o600`.
/// iceoryx2 0.10 gives that one file `0o666` with `fchmod`, past any umask, so that other users
/// may join a domain; every other file of a domain is already `0o600`/`0o400`, and a run's
/// domain is one user's (docs/security.md). Only a file that has group or other bits is
/// touched: while iceoryx2 initializes the file it is `0o200`, and its owner-read bit is what
/// tells iceoryx2 that it is ready. Best effort (a file of another owner stays as it is);
/// returns how many were narrowed.
pub fn restrict_management_file(domain: &str) -> usize {
    use std::os::unix::fs::PermissionsExt;
    files(domain, Files::All)
        .into_iter()
        .filter(|name| name.ends_with("global_mgmt"))
        .map(|name| std::path::Path::new("/dev/shm").join(name))
        .filter(|path| {
            std::fs::metadata(path).is_ok_and(|m| m.permissions().mode() & 0o077 != 0)
                && std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).is_ok()
        })
        .count()
}

/// Every file of `domain` in /dev/shm, iceoryx2's management file included.
pub fn domain_files(domain: &str) -> Vec<String> {
    files(domain, Files::All)
}

/// The files of `domain` in /dev/shm, but iceoryx2's management file (what is left of nodes
/// and services that did not clean up).
pub fn domain_leftovers(domain: &str) -> Vec<String> {
    files(domain, Files::ButManagement)
}

#[derive(Clone, Copy, PartialEq)]
enum Files {
    All,
    ButManagement,
}

fn files(domain: &str, which: Files) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    entries
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| {
            name.starts_with(domain) && (which == Files::All || !name.ends_with("global_mgmt"))
        })
        .collect()
}

fn remove_files(domain: &str, which: Files) -> usize {
    files(domain, which)
        .into_iter()
        .filter(|name| std::fs::remove_file(std::path::Path::new("/dev/shm").join(name)).is_ok())
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Bus, MeasurementSample, topic};
    use iceoryx2::service::ipc;

    #[test]
    fn an_owned_domain_leaves_nothing_in_dev_shm() {
        let domain = OwnedDomain::new("owned");
        let name = domain.name().to_string();
        {
            let bus = Bus::<ipc::Service>::new(&name, "owner").unwrap();
            let _out = bus
                .outbox::<MeasurementSample>(topic::MEASUREMENT, &[])
                .unwrap();
            assert!(
                !files(&name, Files::All).is_empty(),
                "the bus made no files"
            );
        }
        // The bus went away cleanly: only iceoryx2's management file is left…
        assert_eq!(domain_leftovers(&name), Vec::<String>::new());
        let all = files(&name, Files::All);
        assert!(
            all.len() == 1 && all[0].ends_with("global_mgmt"),
            "expected the management file alone: {all:?}"
        );
        // …and the owner removes it too.
        drop(domain);
        assert_eq!(files(&name, Files::All), Vec::<String>::new());
    }

    #[test]
    fn every_file_of_a_domain_is_the_owners_alone() {
        use std::os::unix::fs::PermissionsExt;
        let domain = OwnedDomain::new("private");
        let bus = Bus::<ipc::Service>::new(domain.name(), "owner").unwrap();
        let _out = bus
            .outbox::<MeasurementSample>(topic::MEASUREMENT, &[])
            .unwrap();
        let all = files(domain.name(), Files::All);
        assert!(all.iter().any(|n| n.ends_with("global_mgmt")), "{all:?}");
        for name in all {
            let mode = std::fs::metadata(std::path::Path::new("/dev/shm").join(&name))
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(mode & 0o077, 0, "{name}: mode {mode:o}");
        }
    }

    #[test]
    fn no_domain_name_begins_another() {
        let a = unique_domain("t");
        let b = unique_domain("t");
        assert_eq!(a.len(), b.len(), "{a} {b}");
        assert!(a == b || !b.starts_with(&a));
    }
}
