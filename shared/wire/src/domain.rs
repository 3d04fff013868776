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

/// The domain a /dev/shm file belongs to, when it is one of [`unique_domain`]'s:
/// `frsba_<tag>_<owner pid>_<9 digits>`, and that owner's pid.
fn unique_domain_of(file: &str) -> Option<(&str, u32)> {
    let rest = file.strip_prefix("frsba_")?;
    let base = file.len() - rest.len();
    // The tag may hold underscores and digits: the domain ends at the first `_<pid>_<9 digits>`.
    for (i, _) in rest.match_indices('_') {
        let tail = &rest[i + 1..];
        let pid_len = tail.bytes().take_while(u8::is_ascii_digit).count();
        if pid_len == 0 || tail.as_bytes().get(pid_len) != Some(&b'_') {
            continue;
        }
        let nanos = &tail[pid_len + 1..];
        if nanos.len() >= 9 && nanos.bytes().take(9).all(|b| b.is_ascii_digit()) {
            let end = base + i + 1 + pid_len + 1 + 9;
            let pid = tail[..pid_len].parse().ok()?;
            return Some((&file[..end], pid));
        }
    }
    None
}

/// True while some iceoryx2 node of `domain` is alive.
fn has_live_node(domain: &str) -> bool {
    use iceoryx2::prelude::*;
    let mut config = Config::global_config().clone();
    let Ok(prefix) = FileName::new(domain.as_bytes()) else {
        return true;
    };
    config.global.prefix = prefix;
    let mut alive = false;
    let listed = Node::<iceoryx2::service::ipc::Service>::list(&config, |state| {
        if matches!(state, NodeState::Alive(_)) {
            alive = true;
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    // A domain that cannot be listed is left alone.
    alive || listed.is_err()
}

/// The domains of runs whose owner died without cleaning up (a `frsba up` or a test killed
/// with SIGKILL): every domain named by [`unique_domain`] whose owner process is gone and
/// that has no live iceoryx2 node left. Removes their files from /dev/shm and returns each
/// such domain with the number of files removed. `frsba up` calls it when it starts.
pub fn sweep_stale_domains() -> Vec<(String, usize)> {
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    let mut domains = std::collections::BTreeMap::new();
    for entry in entries.filter_map(Result::ok) {
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some((domain, pid)) = unique_domain_of(&name) {
            domains.insert(domain.to_string(), pid);
        }
    }
    domains
        .into_iter()
        .filter(|(_, pid)| !std::path::Path::new(&format!("/proc/{pid}")).exists())
        .filter(|(domain, _)| !has_live_node(domain))
        .map(|(domain, _)| {
            let n = remove_domain(&domain);
            (domain, n)
        })
        .filter(|(_, n)| *n > 0)
        .collect()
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
    fn files_of_unique_domains_name_their_domain_and_owner() {
        let d = unique_domain("up");
        let file = format!("{d}iox2_4f3a.service");
        let (domain, pid) = unique_domain_of(&file).unwrap();
        assert_eq!((domain, pid), (d.as_str(), std::process::id()));
        let (domain, pid) = unique_domain_of("frsba_wiretest_lossless_12_000000042x").unwrap();
        assert_eq!((domain, pid), ("frsba_wiretest_lossless_12_000000042", 12));
        assert_eq!(unique_domain_of("frsba_up_12_42"), None);
        assert_eq!(unique_domain_of("iox2_frsba_up_1_000000001"), None);
    }

    /// A domain whose owner died (simulated: a pid that cannot exist) and whose nodes are gone
    /// is swept; one whose owner lives is not.
    #[test]
    fn stale_domains_are_swept_and_live_ones_kept() {
        let live = OwnedDomain::new("sweeplive");
        let bus = Bus::<ipc::Service>::new(live.name(), "owner").unwrap();
        let _out = bus
            .outbox::<MeasurementSample>(topic::MEASUREMENT, &[])
            .unwrap();
        // pid_max is at most 2^22: this owner cannot be running.
        let dead = "frsba_sweepdead_9999999_000000001".to_string();
        let path = std::path::Path::new("/dev/shm").join(format!("{dead}iox2_left_behind"));
        std::fs::write(&path, b"x").unwrap();
        let swept = sweep_stale_domains();
        assert!(swept.contains(&(dead.clone(), 1)), "{swept:?}");
        assert!(!path.exists());
        assert!(swept.iter().all(|(d, _)| d != live.name()), "{swept:?}");
        assert!(!files(live.name(), Files::All).is_empty());
    }

    #[test]
    fn no_domain_name_begins_another() {
        let a = unique_domain("t");
        let b = unique_domain("t");
        assert_eq!(a.len(), b.len(), "{a} {b}");
        assert!(a == b || !b.starts_with(&a));
    }
}
