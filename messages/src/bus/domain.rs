//! Shared-memory domains: iceoryx2's configuration per domain (`FLOCK_SHM_DOMAIN`), and
//! the clean-up of what dead processes and finished domains leave in /dev/shm.

use super::{Bus, BusError, Ipc};
use iceoryx2::prelude::*;

/// The environment variable that separates shared-memory domains: processes with different
/// values (or one with and one without) never see each other's services, as if they ran
/// on different hosts (the network tests run two "hosts" on one machine this way).
pub const SHM_DOMAIN_ENV: &str = "FLOCK_SHM_DOMAIN";

/// iceoryx2's configuration for this process: the default one, with the file prefix of
/// the shared-memory domain if `FLOCK_SHM_DOMAIN` is set.
pub(super) fn shm_config() -> Result<&'static Config, BusError> {
    static CONFIG: std::sync::OnceLock<Result<Config, String>> = std::sync::OnceLock::new();
    CONFIG
        .get_or_init(|| domain_config(std::env::var(SHM_DOMAIN_ENV).ok().as_deref()).map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|m| BusError::Domain(m.clone()))
}

/// iceoryx2's default configuration, with the file prefix of shared-memory `domain` if any.
pub(super) fn domain_config(domain: Option<&str>) -> Result<Config, BusError> {
    set_log_level(LogLevel::Error); // before iceoryx2 warns that it found no config file
    let mut c = Config::global_config().clone();
    if let Some(domain) = domain {
        let bad = BusError::Domain;
        let ok =
            !domain.is_empty() && domain.len() <= 32 && domain.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !ok {
            return Err(bad(format!("{SHM_DOMAIN_ENV}={domain:?}: use 1-32 letters, digits or '_'")));
        }
        c.global.prefix = FileName::new(format!("iox2_{domain}_").as_bytes()).map_err(|e| bad(format!("{e:?}")))?;
    }
    Ok(c)
}

impl Bus {
    /// Removes what processes that died without cleaning up (SIGKILL, a crash) left in
    /// shared memory; returns how many dead nodes it removed.
    pub fn clean_dead_nodes() -> usize {
        let mut dead = Vec::new();
        let Ok(config) = shm_config() else { return 0 };
        let _ = Node::<Ipc>::list(config, |state| {
            if let NodeState::Dead(view) = state {
                dead.push(view);
            }
            CallbackProgression::Continue
        });
        dead.into_iter().filter(|v| v.clone().try_remove_stale_resources().is_ok()).count()
    }

    /// The files shared-memory domain `domain` holds in /dev/shm (iceoryx2 names them
    /// `iox2_<domain>_...`).
    pub fn domain_files(domain: &str) -> std::io::Result<Vec<std::path::PathBuf>> {
        domain_config(Some(domain))
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()))?;
        let prefix = format!("iox2_{domain}_");
        let mut files = Vec::new();
        for e in std::fs::read_dir("/dev/shm")? {
            let e = e?;
            if e.file_name().to_str().is_some_and(|n| n.starts_with(&prefix)) {
                files.push(e.path());
            }
        }
        files.sort();
        Ok(files)
    }

    /// Removes a shared-memory domain that no process uses any more: its dead nodes'
    /// resources, then the one file iceoryx2 keeps per domain (`..._node.global_mgmt`), which
    /// a domain made for one run or one test would otherwise leave behind. Refuses while a
    /// node of the domain lives. Returns how many files it removed.
    pub fn remove_domain(domain: &str) -> Result<usize, BusError> {
        let config = domain_config(Some(domain))?;
        let (mut alive, mut dead) = (0, Vec::new());
        let _ = Node::<Ipc>::list(&config, |state| {
            match state {
                NodeState::Dead(view) => dead.push(view),
                _ => alive += 1,
            }
            CallbackProgression::Continue
        });
        if alive > 0 {
            return Err(BusError::Domain(format!("cannot remove {domain}: {alive} node(s) of it still live")));
        }
        for v in dead {
            let _ = v.try_remove_stale_resources();
        }
        let io = |e: std::io::Error| BusError::Domain(format!("remove {domain}: {e}"));
        let files = Bus::domain_files(domain).map_err(io)?;
        for f in &files {
            std::fs::remove_file(f).map_err(io)?;
        }
        Ok(files.len())
    }
}
