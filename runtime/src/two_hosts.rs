//! Two hosts on one machine, for the tests and the bench of a deployment split over a link:
//! two network namespaces joined by a veth pair, made by [`TwoHosts::create`] and removed when
//! it is dropped. Their traffic stays between the two namespaces (neither has another
//! interface or a route out). Needs what `ip netns` needs: root, or `CAP_SYS_ADMIN` and
//! `CAP_NET_ADMIN`.

use std::process::Command;

/// Address of the local host (the acting one) on the veth pair.
pub const LOCAL_ADDR: &str = "10.77.0.1";
/// Address of the remote host.
pub const REMOTE_ADDR: &str = "10.77.0.2";
/// The veth interface's name inside each namespace.
const INTERFACE: &str = "link0";

/// Why the hosts could not be made or changed.
#[derive(Debug, thiserror::Error)]
pub enum TwoHostsError {
    /// `ip` could not be run.
    #[error("running `ip {0}`")]
    Spawn(String, #[source] std::io::Error),
    /// `ip` refused (no permission, no netns support).
    #[error("`ip {args}` failed: {stderr}")]
    Ip {
        /// Its arguments.
        args: String,
        /// What it said.
        stderr: String,
    },
}

/// The two namespaces (named `coi-<tag>-local` and `coi-<tag>-remote`).
#[derive(Debug)]
pub struct TwoHosts {
    local: String,
    remote: String,
}

impl TwoHosts {
    /// Makes both namespaces, the veth pair between them with [`LOCAL_ADDR`] and
    /// [`REMOTE_ADDR`], and brings every interface up. `tag` makes the names unique (a pid).
    pub fn create(tag: &str) -> Result<Self, TwoHostsError> {
        let hosts = Self {
            local: format!("coi-{tag}-local"),
            remote: format!("coi-{tag}-remote"),
        };
        // A name left by an earlier process with the same pid (a killed run) goes first.
        for ns in [&hosts.local, &hosts.remote] {
            let _ = ip(&["netns", "del", ns]);
        }
        ip(&["netns", "add", &hosts.local])?;
        ip(&["netns", "add", &hosts.remote])?;
        ip(&[
            "link",
            "add",
            INTERFACE,
            "netns",
            &hosts.local,
            "type",
            "veth",
            "peer",
            "name",
            INTERFACE,
            "netns",
            &hosts.remote,
        ])?;
        for (ns, addr) in [(&hosts.local, LOCAL_ADDR), (&hosts.remote, REMOTE_ADDR)] {
            ip(&[
                "-n",
                ns,
                "addr",
                "add",
                &format!("{addr}/24"),
                "dev",
                INTERFACE,
            ])?;
            ip(&["-n", ns, "link", "set", INTERFACE, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }

    /// The command prefix that runs a program on the local host.
    pub fn launch_local(&self) -> Vec<String> {
        launch(&self.local)
    }

    /// The command prefix that runs a program on the remote host (a task file's
    /// `hosts.<name>.launch`).
    pub fn launch_remote(&self) -> Vec<String> {
        launch(&self.remote)
    }

    /// Takes the link down (`up = false`: nothing passes in either direction) or up again.
    pub fn set_link(&self, up: bool) -> Result<(), TwoHostsError> {
        let state = if up { "up" } else { "down" };
        ip(&["-n", &self.local, "link", "set", INTERFACE, state])
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes its end of the veth pair, and with it the other end.
        for ns in [&self.local, &self.remote] {
            let _ = ip(&["netns", "del", ns]);
        }
    }
}

fn launch(ns: &str) -> Vec<String> {
    ["ip", "netns", "exec", ns].map(String::from).to_vec()
}

fn ip(args: &[&str]) -> Result<(), TwoHostsError> {
    let joined = args.join(" ");
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| TwoHostsError::Spawn(joined.clone(), e))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(TwoHostsError::Ip {
            args: joined,
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        })
    }
}
