//! Who owns which deployment, so that one left behind by a killed owner can be found and
//! removed by the next `coi` command.
//!
//! iceoryx2 names a deployment's files `coi_<name>_…`, and names may contain `_`, so the names
//! cannot be read back from the files. Instead an owner (the `coi` process that opened the
//! deployment) writes `<iceoryx2 root>/coi-deployments/<name>` with its pid and start time, and
//! removes it after releasing the deployment. An entry whose owner is gone marks a stale
//! deployment.

use std::fs;
use std::path::PathBuf;

use crate::deployment::{Deployment, DeploymentError};

/// Folder of the registry inside iceoryx2's root folder.
const REGISTRY_DIR: &str = "coi-deployments";

/// A deployment registered to this process. Dropping it releases the deployment and, once
/// nothing of it is alive, removes the entry; on an early exit that leaves a node running, the
/// entry stays for the next sweep.
#[derive(Debug)]
pub struct Registration {
    entry: PathBuf,
    deployment: Deployment,
}

impl Drop for Registration {
    fn drop(&mut self) {
        if self.deployment.release().unwrap_or(false) {
            let _ = fs::remove_file(&self.entry);
        }
    }
}

/// A stale deployment that was removed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Swept {
    /// Its name.
    pub name: String,
    /// Files removed (shared memory and iceoryx2's records).
    pub files: usize,
}

/// A stale deployment that could not be removed because some node of it is alive (a process
/// that outlived its supervisor).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StillAlive {
    /// Its name.
    pub name: String,
    /// Nodes alive.
    pub nodes: usize,
}

fn registry_dir() -> PathBuf {
    let config = iceoryx2::config::Config::default();
    PathBuf::from(config.global.root_path().to_string()).join(REGISTRY_DIR)
}

/// The start time of process `pid` in clock ticks since boot (field 22 of `/proc/<pid>/stat`),
/// which tells a live owner from a new process that got the same pid.
fn start_time(pid: u32) -> Option<u64> {
    let stat = fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let after_name = &stat[stat.rfind(')')? + 1..];
    after_name.split_whitespace().nth(19)?.parse().ok()
}

fn owner_alive(entry: &str) -> bool {
    let mut fields = entry.split_whitespace().map(str::parse::<u64>);
    match (fields.next(), fields.next()) {
        (Some(Ok(pid)), Some(Ok(started))) => {
            u32::try_from(pid).is_ok_and(|pid| start_time(pid) == Some(started))
        }
        // Unreadable: not ours to judge as stale.
        _ => true,
    }
}

impl Deployment {
    /// Registers this process as the owner of the deployment, until the returned
    /// [`Registration`] is dropped.
    pub fn register(&self) -> Result<Registration, DeploymentError> {
        let dir = registry_dir();
        let io = |e: std::io::Error| DeploymentError::Registry {
            path: dir.clone(),
            detail: e.to_string(),
        };
        fs::create_dir_all(&dir).map_err(io)?;
        let pid = std::process::id();
        let started = start_time(pid).unwrap_or(0);
        let entry = dir.join(self.name());
        fs::write(&entry, format!("{pid} {started}\n")).map_err(io)?;
        Ok(Registration {
            entry,
            deployment: self.clone(),
        })
    }
}

/// The names of every registered deployment.
pub(crate) fn registered_names() -> Vec<String> {
    fs::read_dir(registry_dir())
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect()
}

/// Removes every registered deployment whose owner is gone and none of whose nodes is alive
/// (the files a SIGKILLed `coi` left behind). Returns what was removed, and the stale ones
/// left alone because a node of theirs still lives.
pub fn sweep_stale_deployments() -> Result<(Vec<Swept>, Vec<StillAlive>), DeploymentError> {
    let dir = registry_dir();
    let mut swept = Vec::new();
    let mut alive = Vec::new();
    let Ok(entries) = fs::read_dir(&dir) else {
        return Ok((swept, alive));
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Ok(text) = fs::read_to_string(entry.path()) else {
            continue;
        };
        if owner_alive(&text) {
            continue;
        }
        let Ok(deployment) = Deployment::new(&name) else {
            // Not a name coi would make: not a deployment of ours.
            let _ = fs::remove_file(entry.path());
            continue;
        };
        let before = deployment.leftover_files().len();
        if !deployment.release()? {
            let (nodes, _) = deployment.reap_dead_nodes()?;
            alive.push(StillAlive { name, nodes });
            continue;
        }
        let after = deployment.leftover_files().len();
        let _ = fs::remove_file(entry.path());
        swept.push(Swept {
            name,
            files: before.saturating_sub(after),
        });
    }
    Ok((swept, alive))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_process_is_an_owner_and_a_reused_pid_is_not() {
        let pid = std::process::id();
        let started = start_time(pid).expect("own start time");
        assert!(owner_alive(&format!("{pid} {started}")));
        assert!(!owner_alive(&format!("{pid} {}", started + 1)));
        assert!(!owner_alive(&format!("{} 1", u32::MAX)));
    }
}
