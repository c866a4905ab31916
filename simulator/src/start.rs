//! Where followers start an episode: one type for every place that says it.

use serde::{Deserialize, Serialize};

/// How followers start an episode. The simulator process's `--start` (`random`,
/// `at-leader`) and the configuration's `episode.imitation_start` (`random`, `at_leader`:
/// where the Imitation follower starts a test episode) name it; `flock`'s commands also
/// take `auto`, the policy's own start (`follower::PolicyKind::start`). The Imitation
/// follower starts at the leader by default (SPEC.md; Section 4.2.2: "the initial states of
/// the imitation follower were the same with the leader").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Start {
    /// SPEC.md's start distribution: offset uniform in a square, heading near the leader's.
    Random,
    /// Exactly the leader's state (the imitation follower of the paper's test protocol).
    AtLeader,
}

/// `--start` of `flock`'s commands: `auto` (None: the policy flown picks, at the leader for
/// the imitation follower of the paper's test protocol, random otherwise) or a [`Start`].
/// A field `start: std::option::Option<Start>` (spelled in full, so that clap takes `auto`
/// for a value rather than for the flag's absence) with `default_value = "auto"` reads it.
#[cfg(feature = "cli")]
pub fn start_or_auto() -> impl clap::builder::TypedValueParser<Value = Option<Start>> {
    use clap::ValueEnum;
    use clap::builder::TypedValueParser;
    let auto = clap::builder::PossibleValue::new(AUTO)
        .help("At the leader's state for imitation (the paper's test protocol), random otherwise");
    let values = std::iter::once(auto).chain(Start::value_variants().iter().filter_map(Start::to_possible_value));
    clap::builder::PossibleValuesParser::new(values)
        .map(|s| if s == AUTO { None } else { Some(Start::from_str(&s, false).expect("one of the values offered")) })
}

/// The `--start` value that leaves the start to the policy.
#[cfg(feature = "cli")]
pub const AUTO: &str = "auto";
