//! `gateway`: one per host; mirrors the run's iceoryx2 services to Zenoh and back (see the
//! library's documentation and PROTOCOL.md). Prints what went through it as JSON at the end
//! (on SIGINT or SIGTERM too, with `"interrupted": true`, exiting 130 or 143).
//! `gateway certs` writes the test CA and host certificates its TLS wants.

use crate::{GatewayOptions, Side, ZenohOptions};
use clap::{FromArgMatches, Parser};
use messages::cli::{ArgList, ToArgs};
use std::process::ExitCode;
use std::time::Duration;

/// `flock gateway`: the gateway process (its flags), or `flock gateway certs`.
///
/// Parsed by hand over the derived parsers of both: clap's derive cannot flatten an
/// `Option` of flags that flatten others (it would always give `None`).
#[derive(Debug, Clone, PartialEq)]
pub enum Gateway {
    /// `flock gateway --run-id ... --side ...`: the process.
    Run(Args),
    /// `flock gateway certs ...` and any later helper.
    Tool(Tool),
}

/// What `flock gateway` does besides being a gateway.
#[derive(Debug, Clone, PartialEq, clap::Subcommand)]
pub enum Tool {
    /// Write a test certificate authority (ca.pem, ca.key) and, per --name, NAME.pem and
    /// NAME.key signed by it, for the gateways' --tls-ca, --tls-cert, --tls-key and --allow
    /// (an authority already in --out signs the new names).
    Certs(crate::certs::CertsArgs),
}

impl FromArgMatches for Gateway {
    fn from_arg_matches(m: &clap::ArgMatches) -> Result<Self, clap::Error> {
        Self::from_arg_matches_mut(&mut m.clone())
    }

    fn update_from_arg_matches(&mut self, m: &clap::ArgMatches) -> Result<(), clap::Error> {
        self.update_from_arg_matches_mut(&mut m.clone())
    }

    fn from_arg_matches_mut(m: &mut clap::ArgMatches) -> Result<Self, clap::Error> {
        Ok(if m.subcommand_name().is_some() {
            Gateway::Tool(Tool::from_arg_matches_mut(m)?)
        } else {
            Gateway::Run(Args::from_arg_matches_mut(m)?)
        })
    }

    fn update_from_arg_matches_mut(&mut self, m: &mut clap::ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches_mut(m)?;
        Ok(())
    }
}

/// The gateway's flags, or a subcommand (never both; --run-id and --side are required
/// only without one).
fn with_tools(cmd: clap::Command) -> clap::Command {
    use clap::Subcommand;
    Tool::augment_subcommands(cmd).args_conflicts_with_subcommands(true).subcommand_negates_reqs(true)
}

impl clap::Args for Gateway {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        with_tools(<Args as clap::Args>::augment_args(cmd))
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

impl clap::CommandFactory for Gateway {
    fn command() -> clap::Command {
        with_tools(<Args as clap::CommandFactory>::command())
    }

    fn command_for_update() -> clap::Command {
        Self::command()
    }
}

impl Parser for Gateway {}

/// Runs `flock gateway ...` (or the `gateway` binary) as parsed.
pub fn dispatch(g: Gateway) -> ExitCode {
    match g {
        Gateway::Run(a) => main(a),
        Gateway::Tool(Tool::Certs(c)) => crate::certs::main(&c),
    }
}

/// The gateway process's flags.
#[derive(Debug, Clone, PartialEq, Parser)]
#[command(name = "gateway", version, about = "Mirrors a flock run between hosts over Zenoh (one gateway per host)")]
pub struct Args {
    /// Run id (the same on every host).
    #[arg(long)]
    pub run_id: String,
    /// What runs on this host: flock (simulator, leader, followers; or a leader flying a
    /// vehicle), learner, or followers (flying vehicles, their leader on another host).
    #[arg(long, value_enum)]
    pub side: Side,
    /// Followers of the run (the learner side creates services sized for them).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096), required_if_eq_any([("side", "learner"), ("side", "followers")]))]
    pub followers: Option<u32>,
    #[command(flatten)]
    pub zenoh: ZenohOptions,
    /// Once the simulator's final state has passed, exit after this long without traffic.
    #[arg(long, default_value_t = 3000)]
    pub idle_exit_ms: u64,
    /// Flock side: transitions held until the learner host acknowledges them; when full
    /// (the learner host unreachable for long), the oldest is dropped and counted.
    #[arg(long, default_value_t = crate::DEFAULT_OUTBOX as u64, value_parser = clap::value_parser!(u64).range(1..=16_777_216))]
    pub outbox: u64,
    /// How long to wait for the run's services to come up (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    pub timeout_ms: u64,
    /// Learner side: take transitions that come without a flock gateway's number (a third
    /// party's Zenoh put, PROTOCOL.md) into the learner; without it they are refused and
    /// counted (`transitions_unnumbered_refused`).
    #[arg(long)]
    pub accept_unnumbered: bool,
}

impl ToArgs for Args {
    fn write_args(&self, a: &mut ArgList) {
        a.value("--run-id", &self.run_id);
        a.choice("--side", self.side);
        a.value_opt("--followers", self.followers);
        a.group(&self.zenoh);
        a.value("--idle-exit-ms", self.idle_exit_ms);
        a.value("--outbox", self.outbox);
        a.value("--timeout-ms", self.timeout_ms);
        a.switch("--accept-unnumbered", self.accept_unnumbered);
    }
}

impl Args {
    /// A gateway of run `run_id` on `side`, every other option at its default.
    pub fn new(run_id: &str, side: Side) -> Args {
        Args {
            run_id: run_id.to_string(),
            side,
            followers: None,
            zenoh: ZenohOptions::default(),
            idle_exit_ms: 3000,
            outbox: crate::DEFAULT_OUTBOX as u64,
            timeout_ms: 30_000,
            accept_unnumbered: false,
        }
    }

    /// What the parser cannot check: no exposure to the network without TLS unless
    /// `--insecure` ([`ZenohOptions::check_exposure`]), and `--accept-unnumbered` only where
    /// transitions are taken. The defaults of the side filled in first.
    pub fn check(&self) -> Result<(), String> {
        if self.accept_unnumbered && self.side != Side::Learner {
            return Err("--accept-unnumbered is for --side learner (only the learner's host takes transitions)".into());
        }
        self.zenoh.clone().with_defaults(self.side == Side::Learner).check_exposure()
    }
}

/// Runs the process with its parsed arguments: the binary's `main` and `flock gateway` both call this.
/// Options are checked before anything starts (exit 2); a stop by SIGINT or SIGTERM prints
/// the report with `"interrupted": true` and exits 130 or 143.
pub fn main(a: Args) -> ExitCode {
    if let Err(e) = a.check() {
        eprintln!("gateway: error: {e}");
        return ExitCode::from(2);
    }
    // Zenoh's own warnings and errors (links closed, handshakes refused); RUST_LOG overrides.
    zenoh::init_log_from_env_or("warn");
    let stop = match messages::signals::install() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("gateway: error: cannot install the signal handlers: {e}");
            return ExitCode::from(1);
        }
    };
    let o = GatewayOptions {
        run_id: a.run_id,
        side: a.side,
        followers: a.followers.unwrap_or(1) as usize,
        zenoh: a.zenoh.with_defaults(a.side == Side::Learner),
        idle_exit: Duration::from_millis(a.idle_exit_ms),
        timeout: Duration::from_millis(a.timeout_ms),
        outbox: a.outbox as usize,
        accept_unnumbered: a.accept_unnumbered,
    };
    match crate::run(&o, stop) {
        Ok(mut r) => {
            r.interrupted = messages::signals::received().is_some();
            println!("{}", serde_json::to_string(&r).expect("a report serialises"));
            if r.interrupted { ExitCode::from(messages::signals::exit_code()) } else { ExitCode::SUCCESS }
        }
        Err(e) => {
            eprintln!("gateway: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn a_command_line_built_from_args_parses_back_to_them() {
        let zenoh = ZenohOptions {
            listen: vec!["tcp/10.0.0.1:7447".into()],
            connect: vec!["tls/10.0.0.2:7448".into(), "tcp/10.0.0.3:7447".into()],
            mode: "client".into(),
            multicast: true,
            tls_ca: Some(PathBuf::from("/tmp/ca.pem")),
            tls_cert: Some(PathBuf::from("/tmp/cert.pem")),
            tls_key: Some(PathBuf::from("/tmp/key.pem")),
            allow: vec!["flock-host".into()],
            insecure: true,
        };
        let a = Args {
            followers: Some(4),
            zenoh,
            idle_exit_ms: 100,
            outbox: 17,
            timeout_ms: 999,
            accept_unnumbered: true,
            ..Args::new("r9", Side::Learner)
        };
        assert_eq!(messages::cli::reparsed(&a).unwrap(), a);
        let plain = Args::new("r9", Side::Flock);
        assert_eq!(messages::cli::reparsed(&plain).unwrap(), plain);
    }

    fn parse(args: &[&str]) -> Result<Gateway, clap::Error> {
        Gateway::try_parse_from(std::iter::once("gateway").chain(args.iter().copied()))
    }

    #[test]
    fn gateway_flags_and_the_certs_subcommand_parse_and_do_not_mix() {
        let g = parse(&["--run-id", "r1", "--side", "flock", "--connect", "tcp/10.0.0.1:7447", "--insecure"]).unwrap();
        let Gateway::Run(a) = g else { panic!("{g:?}") };
        assert_eq!((a.run_id.as_str(), a.side, a.zenoh.insecure), ("r1", Side::Flock, true));
        assert_eq!(a.zenoh.connect, ["tcp/10.0.0.1:7447"]);
        let g = parse(&["certs", "--out", "d", "--name", "a", "--name", "b"]).unwrap();
        let Gateway::Tool(Tool::Certs(c)) = g else { panic!("{g:?}") };
        assert_eq!((c.out.to_str(), c.names, c.force), (Some("d"), vec!["a".to_string(), "b".into()], false));
        assert!(parse(&["--run-id", "r1", "--side", "flock", "certs", "--out", "d", "--name", "a"]).is_err());
        assert!(parse(&["certs", "--out", "d"]).is_err(), "a name is needed");
        assert!(parse(&["--run-id", "r1"]).is_err(), "--side is needed");
        assert!(parse(&[]).is_err());
    }

    #[test]
    fn exposure_and_unnumbered_transitions_off_the_learner_side_are_refused_before_anything_starts() {
        let mut a = Args::new("r1", Side::Learner);
        assert_eq!(a.check(), Ok(()), "the default: loopback");
        a.zenoh.listen = vec!["tcp/0.0.0.0:7447".into()];
        assert!(a.check().unwrap_err().contains("listen on tcp/0.0.0.0:7447 without TLS"));
        a.zenoh.insecure = true;
        assert_eq!(a.check(), Ok(()));
        a.accept_unnumbered = true;
        assert_eq!(a.check(), Ok(()));
        let f = Args { accept_unnumbered: true, ..Args::new("r1", Side::Flock) };
        assert!(f.check().unwrap_err().contains("--side learner"));
    }
}
