//! `flock experiment`: the paper's experiments (`table2`, `readings`, `ablations`) and the
//! project's own (`td-sign`: why the CACER family trails; `flock`: many followers in one
//! plane).

pub mod ablations_cmd;
pub mod flock_cmd;
pub mod readings_cmd;
pub mod table2_cmd;
pub mod td_sign_cmd;

use anyhow::Result;

/// The experiments of `flock experiment`.
#[derive(Debug, clap::Subcommand)]
pub enum ExperimentCommand {
    /// Train every method, evaluate each with the Table 2 protocol, print a table shaped like
    /// the paper's (mean and spread over seeds), write curves and results to a run folder.
    Table2(table2_cmd::Table2Args),
    /// Score the two followers that learn nothing (Imitation, and wings level from the
    /// random start) with the Table 2 protocol under every reading of the environment in a
    /// folder of configuration files, beside the paper's Imitation row.
    Readings(readings_cmd::ReadingsArgs),
    /// Train one method under a baseline configuration and under each variant of a folder
    /// (one change each), same seeds and budget, and print what each change moves.
    Ablations(ablations_cmd::AblationsArgs),
    /// Why the CACER family trails DDPG: train one method, and at each milestone measure how
    /// often the sign of a TD error agrees with the true advantage of the explored action
    /// (paired rollouts with common random numbers), with the correlation of a - Act(z) and
    /// delta over the actor's batches during training.
    TdSign(td_sign_cmd::TdSignArgs),
    /// Many followers in one plane (SPEC-FLOCK.md): every baseline (blind, blind + the
    /// separation rule, Imitation) and every learned shared policy at every flock size, the
    /// table of in band, G_Ave, collisions, LoS and min separation, and its figures.
    Flock(flock_cmd::FlockArgs),
}

/// Runs one experiment, printing its table and writing its run folder.
pub fn run(which: ExperimentCommand) -> Result<()> {
    match which {
        ExperimentCommand::Table2(a) => table2_cmd::run(a),
        ExperimentCommand::Readings(a) => readings_cmd::run(a),
        ExperimentCommand::Ablations(a) => ablations_cmd::run(a),
        ExperimentCommand::TdSign(a) => td_sign_cmd::run(a),
        ExperimentCommand::Flock(a) => flock_cmd::run(a),
    }
}
