//! The gateway's Zenoh configuration: endpoints, mode, scouting, TLS with mutual
//! authentication and access control. With no options at all it works on one machine: the
//! learner side listens on tcp/127.0.0.1:7447 and the flock side connects there. Off
//! loopback it wants TLS, or `--insecure` ([`ZenohOptions::check_exposure`]).

use anyhow::{Context, Result, ensure};
use std::net::IpAddr;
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
    /// Allow plain TCP off loopback (and multicast scouting without TLS): anyone who can
    /// reach the port could feed the learner or read the run. Without it such a gateway
    /// refuses to start.
    #[arg(long)]
    pub insecure: bool,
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
            insecure: false,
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
        a.switch("--insecure", self.insecure);
    }
}

/// Whether an endpoint (`proto/address[?metadata][#config]`) reaches only this machine: a
/// loopback address (127.0.0.0/8, ::1) or `localhost`. 0.0.0.0 and [::] (every interface)
/// do not, nor does anything that does not parse.
pub fn is_loopback(endpoint: &str) -> bool {
    let Some((_, address)) = endpoint.split_once('/') else { return false };
    let address = address.split(['?', '#']).next().unwrap_or("");
    let host = match address.strip_prefix('[') {
        Some(rest) => match rest.split_once(']') {
            Some((host, _)) => host,
            None => return false,
        },
        None => address.rsplit_once(':').map_or(address, |(host, _)| host),
    };
    if host.eq_ignore_ascii_case("localhost") {
        return true;
    }
    match host.parse::<IpAddr>() {
        Ok(IpAddr::V4(a)) => a.is_loopback(),
        Ok(IpAddr::V6(a)) => a.is_loopback() || a.to_ipv4_mapped().is_some_and(|a| a.is_loopback()),
        Err(_) => false,
    }
}

/// Whether an endpoint is a TLS one.
pub fn is_tls(endpoint: &str) -> bool {
    endpoint.starts_with("tls/")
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

    /// What these options would open to the network without TLS, if anything: listening on
    /// or connecting to a plain endpoint off loopback, or multicast scouting without TLS
    /// (the gateway would announce itself to, and connect over plain TCP to, whoever answers
    /// on the local network). `--insecure` is not looked at here.
    pub fn exposure(&self) -> Option<String> {
        let plain = |e: &&String| !is_tls(e) && !is_loopback(e);
        let why = "whoever can reach the port or sits on the way could feed the learner transitions or read the run";
        if let Some(e) = self.listen.iter().find(plain) {
            return Some(format!("listen on {e} without TLS: {why}"));
        }
        if let Some(e) = self.connect.iter().find(plain) {
            return Some(format!("connect to {e} without TLS: {why}"));
        }
        if self.multicast && self.tls_ca.is_none() {
            return Some(
                "scout by multicast without TLS: whoever answers on the local network would be connected to, \
                 and could feed the learner transitions or read the run"
                    .into(),
            );
        }
        None
    }

    /// Refuses an exposure ([`ZenohOptions::exposure`]) unless `--insecure` was given: the
    /// one line to say why and what to do.
    pub fn check_exposure(&self) -> std::result::Result<(), String> {
        match self.exposure() {
            Some(what) if !self.insecure => Err(format!(
                "refusing to {what}; set up TLS (`flock gateway certs --out certs --name <host> --name <other host>`, copy the files, \
                 then tls/ endpoints with --tls-ca ca.pem --tls-cert <host>.pem --tls-key <host>.key --allow <other host>), \
                 or give --insecure on a network you trust"
            )),
            _ => Ok(()),
        }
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
            // TLS links only, in and out: no plain TCP link with a peer found by scouting.
            set("transport/link/protocols", "[\"tls\"]".into())?;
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

    #[test]
    fn loopback_is_127_slash_8_the_ipv6_loopback_and_localhost() {
        for e in [
            "tcp/127.0.0.1:7447",
            "tcp/127.1.2.3:7447",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "tcp/LocalHost:7447",
            "tcp/[::ffff:127.0.0.1]:7447",
            "tcp/127.0.0.1:7447#iface=lo",
            "tcp/127.0.0.1:7447?prio=1",
        ] {
            assert!(is_loopback(e), "{e}");
        }
        for e in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tcp/10.0.0.1:7447",
            "tcp/192.168.1.2:7447",
            "tcp/[fe80::1]:7447",
            "tcp/learner-host:7447",
            "tcp/localhost.example.org:7447",
            "tcp/128.0.0.1:7447",
            "garbage",
            "tcp/[::1:7447",
        ] {
            assert!(!is_loopback(e), "{e}");
        }
    }

    #[test]
    fn plain_tcp_off_loopback_and_multicast_without_tls_are_exposures_that_insecure_allows() {
        let o = |listen: &[&str], connect: &[&str]| ZenohOptions {
            listen: listen.iter().map(|s| s.to_string()).collect(),
            connect: connect.iter().map(|s| s.to_string()).collect(),
            ..Default::default()
        };
        // On one machine, and over TLS anywhere: nothing to refuse.
        assert_eq!(ZenohOptions::default().with_defaults(true).exposure(), None);
        assert_eq!(ZenohOptions::default().with_defaults(false).exposure(), None);
        assert_eq!(o(&["tcp/127.0.0.1:7447"], &["tcp/[::1]:7448", "tcp/localhost:7449"]).exposure(), None);
        assert_eq!(o(&["tls/0.0.0.0:7447"], &["tls/10.0.0.2:7447"]).exposure(), None);
        // Off loopback in plain TCP, either way: refused, the endpoint named.
        let listen = o(&["tcp/0.0.0.0:7447"], &[]);
        assert!(listen.exposure().unwrap().starts_with("listen on tcp/0.0.0.0:7447 without TLS: "));
        let connect = o(&["tcp/127.0.0.1:7447"], &["tcp/10.0.0.2:7447"]);
        assert!(connect.exposure().unwrap().starts_with("connect to tcp/10.0.0.2:7447 without TLS: "));
        assert!(o(&["tcp/[::]:7447"], &[]).exposure().is_some());
        // Multicast scouting finds (and is found by) anyone on the network: TLS or --insecure.
        let scouting = ZenohOptions { multicast: true, ..o(&["tcp/127.0.0.1:7447"], &[]) };
        assert!(scouting.exposure().unwrap().starts_with("scout by multicast without TLS: "));
        let tls = ZenohOptions {
            tls_ca: Some("ca.pem".into()),
            tls_cert: Some("h.pem".into()),
            tls_key: Some("h.key".into()),
            ..o(&["tls/0.0.0.0:7447"], &[])
        };
        assert_eq!(ZenohOptions { multicast: true, ..tls }.exposure(), None);
        // The error says why and how; --insecure lets all of it through.
        let e = listen.check_exposure().unwrap_err();
        assert!(!e.contains('\n'), "one line: {e}");
        for word in [
            "tcp/0.0.0.0:7447",
            "feed the learner",
            "flock gateway certs",
            "--tls-ca",
            "--tls-cert",
            "--tls-key",
            "--insecure",
        ] {
            assert!(e.contains(word), "{word}: {e}");
        }
        for x in [listen, connect, scouting] {
            assert!(x.check_exposure().is_err());
            assert!(ZenohOptions { insecure: true, ..x }.check_exposure().is_ok());
        }
    }
}
