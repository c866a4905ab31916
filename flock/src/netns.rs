//! Two "hosts" on one machine: network namespaces joined by a veth pair, each with an
//! address of its own and its own shared-memory domain (FLOCK_SHM_DOMAIN), as the network
//! tests and `flock bench transport --across veth` use them. Needs root and iproute2.

use std::path::Path;
use std::process::{Command, Stdio};

/// Two namespaces joined by a veth pair; removed on drop.
#[derive(Debug)]
pub struct Hosts {
    /// The namespaces (also each host's shared-memory domain).
    pub ns: [String; 2],
    /// Each host's address on the veth link.
    pub addr: [String; 2],
    /// The veth end in each namespace.
    pub veth: [String; 2],
}

/// `ip` with these arguments succeeded.
pub fn ip(args: &[&str]) -> bool {
    Command::new("ip").args(args).stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok_and(|s| s.success())
}

/// Why the two hosts cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum NetnsError {
    /// No namespaces on this machine: not root, or no iproute2.
    #[error("cannot create network namespaces here (needs root and iproute2: `ip netns add` failed)")]
    Unavailable,
    /// An `ip` command of the setup failed (its arguments).
    #[error("setting up the namespaces failed at `ip {0}`")]
    Setup(String),
}

impl Hosts {
    /// Namespaces `fl<tag>a<pid>` and `fl<tag>b<pid>` on 10.<n>.7.0/24 (`tag`: a few letters).
    pub fn create(tag: &str) -> Result<Hosts, NetnsError> {
        let id = std::process::id() % 10_000;
        let ns = [format!("fl{tag}a{id}"), format!("fl{tag}b{id}")];
        let net = 20 + (id % 200);
        let addr = [format!("10.{net}.7.1"), format!("10.{net}.7.2")];
        let veth = [format!("v{tag}a{id}"), format!("v{tag}b{id}")];
        if !ip(&["netns", "add", &ns[0]]) {
            return Err(NetnsError::Unavailable);
        }
        // From here on, drop removes what was made.
        let h = Hosts { ns, addr, veth };
        let (va, vb) = (&h.veth[0], &h.veth[1]);
        let cidr = [format!("{}/24", h.addr[0]), format!("{}/24", h.addr[1])];
        let steps: [Vec<&str>; 10] = [
            vec!["netns", "add", &h.ns[1]],
            vec!["link", "add", va, "type", "veth", "peer", "name", vb],
            vec!["link", "set", va, "netns", &h.ns[0]],
            vec!["link", "set", vb, "netns", &h.ns[1]],
            vec!["-n", &h.ns[0], "addr", "add", &cidr[0], "dev", va],
            vec!["-n", &h.ns[1], "addr", "add", &cidr[1], "dev", vb],
            vec!["-n", &h.ns[0], "link", "set", va, "up"],
            vec!["-n", &h.ns[1], "link", "set", vb, "up"],
            vec!["-n", &h.ns[0], "link", "set", "lo", "up"],
            vec!["-n", &h.ns[1], "link", "set", "lo", "up"],
        ];
        for s in &steps {
            if !ip(s) {
                return Err(NetnsError::Setup(s.join(" ")));
            }
        }
        Ok(h)
    }

    /// `program` on host `k`, in its namespace and its shared-memory domain.
    pub fn cmd(&self, k: usize, program: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns[k], "env", &format!("{}={}", messages::bus::SHM_DOMAIN_ENV, self.ns[k])]);
        c.arg(program);
        c
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for n in &self.ns {
            ip(&["netns", "del", n]);
        }
    }
}
