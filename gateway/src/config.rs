//! The gateway's Zenoh configuration: endpoints, mode, scouting, TLS with mutual
//! authentication and access control. With no options at all it works on one machine: the
//! learner side listens on tcp/127.0.0.1:7447 and the flock side connects there.

use anyhow::{Context, Result, ensure};
use std::path::PathBuf;

#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct ZenohOptions {
    /// Endpoints to listen on (e.g. tcp/0.0.0.0:7447, tls/10.0.0.1:7447) [default: the learner
    /// side listens on tcp/127.0.0.1:7447].
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoints to connect to [default: the flock side connects to tcp/127.0.0.1:7447].
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh mode: peer, or client (of a router).
    #[arg(long, default_value = "peer", value_parser = ["peer", "client"])]
    pub mode: String,
    /// Find peers by multicast scouting too (off: explicit endpoints work everywhere).
    #[arg(long)]
    pub multicast: bool,
    /// TLS: the certificate authority every peer's certificate must be signed by.
    #[arg(long, value_name = "PEM", requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// TLS: this peer's certificate (its common name is its identity for access control).
    #[arg(long, value_name = "PEM")]
    pub tls_cert: Option<PathBuf>,
    /// TLS: this peer's private key.
    #[arg(long, value_name = "PEM")]
    pub tls_key: Option<PathBuf>,
    /// Access control: only peers whose certificate has one of these common names may put
    /// or receive the run's data (repeat the flag; needs TLS).
    #[arg(long = "allow", value_name = "COMMON_NAME", requires = "tls_ca")]
    pub allow: Vec<String>,
}

impl Default for ZenohOptions {
    /// As the command line leaves them: a peer, no endpoints, no TLS.
    fn default() -> ZenohOptions {
        ZenohOptions {
            listen: Vec::new(),
            connect: Vec::new(),
            mode: "peer".into(),
            multicast: false,
            tls_ca: None,
            tls_cert: None,
            tls_key: None,
            allow: Vec::new(),
        }
    }
}

impl messages::cli::ToArgs for ZenohOptions {
    fn write_args(&self, a: &mut messages::cli::ArgList) {
        for e in &self.listen {
            a.value("--listen", e);
        }
        for e in &self.connect {
            a.value("--connect", e);
        }
        a.value("--mode", &self.mode);
        a.switch("--multicast", self.multicast);
        a.path_opt("--tls-ca", self.tls_ca.as_deref());
        a.path_opt("--tls-cert", self.tls_cert.as_deref());
        a.path_opt("--tls-key", self.tls_key.as_deref());
        for n in &self.allow {
            a.value("--allow", n);
        }
    }
}

fn json_list(v: &[String]) -> String {
    serde_json::to_string(v).expect("strings serialise")
}

fn path(p: &std::path::Path) -> Result<String> {
    ensure!(p.exists(), "{} does not exist", p.display());
    Ok(serde_json::to_string(&p.display().to_string())?)
}

impl ZenohOptions {
    /// The defaults of one side filled in.
    pub fn with_defaults(mut self, learner_side: bool) -> ZenohOptions {
        if self.listen.is_empty() && self.connect.is_empty() {
            let ep = "tcp/127.0.0.1:7447".to_string();
            if learner_side {
                self.listen.push(ep);
            } else {
                self.connect.push(ep);
            }
        }
        self
    }

    pub fn to_config(&self) -> Result<zenoh::Config> {
        let mut c = zenoh::Config::default();
        let mut set = |key: &str, value: String| -> Result<()> {
            c.insert_json5(key, &value).map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
        };
        set("mode", serde_json::to_string(&self.mode)?)?;
        set("scouting/multicast/enabled", self.multicast.to_string())?;
        set("listen/endpoints", json_list(&self.listen))?;
        set("connect/endpoints", json_list(&self.connect))?;
        // Keep retrying a lost or not-yet-listening peer (a cut link comes back by itself).
        set("connect/timeout_ms", "-1".into())?;
        set("connect/exit_on_failure", "false".into())?;
        if let Some(ca) = &self.tls_ca {
            let (cert, key) = (
                self.tls_cert.as_deref().context("--tls-cert is needed with --tls-ca")?,
                self.tls_key.as_deref().context("--tls-key is needed with --tls-ca")?,
            );
            for e in self.listen.iter().chain(&self.connect) {
                ensure!(e.starts_with("tls/"), "with TLS every endpoint must be tls/...: {e}");
            }
            set("transport/link/tls/root_ca_certificate", path(ca)?)?;
            set("transport/link/tls/listen_certificate", path(cert)?)?;
            set("transport/link/tls/listen_private_key", path(key)?)?;
            set("transport/link/tls/connect_certificate", path(cert)?)?;
            set("transport/link/tls/connect_private_key", path(key)?)?;
            set("transport/link/tls/enable_mtls", "true".into())?;
            set("transport/link/tls/verify_name_on_connect", "false".into())?;
        }
        if !self.allow.is_empty() {
            let rules = serde_json::json!([{
                "id": "flock-peers",
                "messages": ["put", "delete", "declare_subscriber", "declare_queryable", "query", "reply",
                    "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"],
                "flows": ["ingress", "egress"],
                "permission": "allow",
                "key_exprs": ["flock/**"],
            }]);
            let subjects = serde_json::json!([{ "id": "authorised", "cert_common_names": self.allow }]);
            let policies = serde_json::json!([{ "rules": ["flock-peers"], "subjects": ["authorised"] }]);
            set("access_control/enabled", "true".into())?;
            set("access_control/default_permission", "\"deny\"".into())?;
            set("access_control/rules", rules.to_string())?;
            set("access_control/subjects", subjects.to_string())?;
            set("access_control/policies", policies.to_string())?;
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_work_on_one_machine() {
        let l = ZenohOptions { mode: "peer".into(), ..Default::default() }.with_defaults(true);
        assert_eq!(l.listen, ["tcp/127.0.0.1:7447"]);
        let f = ZenohOptions { mode: "peer".into(), ..Default::default() }.with_defaults(false);
        assert_eq!(f.connect, ["tcp/127.0.0.1:7447"]);
        assert!(l.to_config().is_ok() && f.to_config().is_ok());
    }

    #[test]
    fn tls_needs_files_that_exist_and_tls_endpoints() {
        let o = ZenohOptions {
            mode: "peer".into(),
            listen: vec!["tcp/127.0.0.1:7447".into()],
            tls_ca: Some("/nonexistent/ca.pem".into()),
            tls_cert: Some("/nonexistent/c.pem".into()),
            tls_key: Some("/nonexistent/k.pem".into()),
            ..Default::default()
        };
        let e = o.to_config().unwrap_err().to_string();
        assert!(e.contains("tls/"), "{e}");
    }
}
