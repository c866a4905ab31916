//! The command line every process of a run shares, and the way back from parsed arguments
//! to a command line: a launcher fills a process's `Args` and starts the child with
//! [`ToArgs::to_args`], so that no launcher spells a flag by hand.

use std::ffi::OsString;
use std::fmt::Display;
use std::path::{Path, PathBuf};

/// Which run a process joins and with which settings.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct RunArgs {
    /// Run id: namespaces every service, so runs on one machine never mix.
    #[arg(long)]
    pub run_id: String,
    /// TOML run file (the simulator's sections and [learner]); the defaults without one.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

impl RunArgs {
    /// A run with the default settings.
    pub fn new(run_id: &str) -> RunArgs {
        RunArgs { run_id: run_id.to_string(), config: None }
    }

    /// A run with the settings of `config`.
    pub fn with_config(run_id: &str, config: &Path) -> RunArgs {
        RunArgs { run_id: run_id.to_string(), config: Some(config.to_path_buf()) }
    }
}

impl ToArgs for RunArgs {
    fn write_args(&self, a: &mut ArgList) {
        a.value("--run-id", &self.run_id);
        a.path_opt("--config", self.config.as_deref());
    }
}

/// A `ValueEnum` value as its command line spells it (`StartArg::AtLeader`: `at-leader`).
pub fn choice_name(v: &impl clap::ValueEnum) -> String {
    v.to_possible_value().map(|p| p.get_name().to_string()).expect("no value of ours is skipped")
}

/// Parsed arguments that can be given back as a command line: parsing `to_args()` gives
/// the same value again (each `Args` tests it).
pub trait ToArgs {
    /// Appends this value's flags.
    fn write_args(&self, a: &mut ArgList);

    /// The flags, without the program name.
    fn to_args(&self) -> Vec<OsString> {
        let mut a = ArgList::default();
        self.write_args(&mut a);
        a.0
    }
}

/// `args` given back as a command line and parsed again: equal to `args` for every
/// `Args` (each one's round-trip test compares them).
pub fn reparsed<A: clap::Parser + ToArgs>(args: &A) -> Result<A, clap::Error> {
    A::try_parse_from(std::iter::once(OsString::from("process")).chain(args.to_args()))
}

/// A command line being written.
#[derive(Debug, Default)]
pub struct ArgList(pub Vec<OsString>);

impl ArgList {
    /// `--flag value`.
    pub fn value(&mut self, flag: &str, v: impl Display) {
        self.0.push(flag.into());
        self.0.push(v.to_string().into());
    }

    /// `--flag value` when there is one.
    pub fn value_opt(&mut self, flag: &str, v: Option<impl Display>) {
        if let Some(v) = v {
            self.value(flag, v);
        }
    }

    /// `--flag path` (paths need not be UTF-8).
    pub fn path(&mut self, flag: &str, p: &Path) {
        self.0.push(flag.into());
        self.0.push(p.as_os_str().to_owned());
    }

    /// `--flag path` when there is one.
    pub fn path_opt(&mut self, flag: &str, p: Option<&Path>) {
        if let Some(p) = p {
            self.path(flag, p);
        }
    }

    /// `--flag value` for a value of a clap `ValueEnum`, spelled as clap parses it.
    pub fn choice(&mut self, flag: &str, v: impl clap::ValueEnum) {
        self.value(flag, choice_name(&v));
    }

    /// `--flag` when set.
    pub fn switch(&mut self, flag: &str, on: bool) {
        if on {
            self.0.push(flag.into());
        }
    }

    /// Another value's flags (a flattened group).
    pub fn group(&mut self, g: &impl ToArgs) {
        g.write_args(self);
    }
}
