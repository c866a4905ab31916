//! The training curve (the paper's Figure 4): G_Ave (Eq. 15) over each block of 100
//! follower-episodes, exploration on. The in-process trainer and the learner process
//! build it the same way, keep it in their checkpoints, and write it as `curve.csv`.

use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::method::MethodKind;
use std::io::Write;
use std::path::Path;

/// Episodes per point of the training curve (N_e = 100 in the paper).
pub const CURVE_BLOCK: u64 = 100;

/// One point of the training curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    /// Episodes completed at the end of the block.
    pub episodes: u64,
    /// G_Ave over the block (Eq. 15 with N_e = block size, exploration on).
    pub g_ave: f64,
    /// Learner updates so far.
    pub updates: u64,
}

/// The points so far and the block in progress.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Curve {
    points: Vec<CurvePoint>,
    /// Mean reward per step of each episode of the block in progress.
    block: Vec<f64>,
    episodes: u64,
}

impl Curve {
    /// The closed blocks, oldest first.
    pub fn points(&self) -> &[CurvePoint] {
        &self.points
    }

    /// Episodes pushed so far.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// One finished episode's mean reward per step; closes a block every 100 episodes.
    pub fn push(&mut self, mean_reward: f64, updates: u64) {
        self.block.push(mean_reward);
        self.episodes += 1;
        if self.episodes.is_multiple_of(CURVE_BLOCK) {
            self.close(updates);
        }
    }

    /// Closes a partial last block (the end of a budget that is not a multiple of 100).
    pub fn close(&mut self, updates: u64) {
        if self.block.is_empty() {
            return;
        }
        let g_ave = simulator::mdp::g_ave(&self.block);
        self.points.push(CurvePoint { episodes: self.episodes, g_ave, updates });
        self.block.clear();
    }

    /// Stores the points and the block in progress (`curve.*`, `trainer.block`).
    pub fn save(&self, ck: &mut Checkpoint) {
        ck.put_u64("curve.episodes", &self.points.iter().map(|c| c.episodes).collect::<Vec<_>>());
        ck.put_u64("curve.updates", &self.points.iter().map(|c| c.updates).collect::<Vec<_>>());
        ck.put_f64("curve.g_ave", &self.points.iter().map(|c| c.g_ave).collect::<Vec<_>>());
        ck.put_f64("trainer.block", &self.block);
        ck.put_u64("curve.pushed", &[self.episodes]);
    }

    /// `episodes_done` is the counter of the checkpoint's owner (older checkpoints do not
    /// store the curve's own).
    pub fn load(ck: &Checkpoint, episodes_done: u64) -> Result<Curve, CheckpointError> {
        let bad = |message: &str| CheckpointError::Invalid { name: "curve".into(), message: message.into() };
        let (eps, ups, gs) = (ck.u64("curve.episodes")?, ck.u64("curve.updates")?, ck.f64("curve.g_ave")?);
        if eps.len() != gs.len() || ups.len() != gs.len() {
            return Err(bad("columns of different lengths"));
        }
        let episodes = if ck.has_array("curve.pushed") {
            *ck.u64("curve.pushed")?.first().ok_or_else(|| bad("curve.pushed is empty"))?
        } else {
            episodes_done
        };
        Ok(Curve {
            points: (0..gs.len()).map(|i| CurvePoint { episodes: eps[i], g_ave: gs[i], updates: ups[i] }).collect(),
            block: ck.f64("trainer.block")?.to_vec(),
            episodes,
        })
    }

    /// `method,seed,episodes,g_ave,updates`: one row per block.
    pub fn write_csv(&self, path: &Path, method: MethodKind, seed: u64) -> std::io::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(f, "method,seed,episodes,g_ave,updates")?;
        for c in &self.points {
            writeln!(f, "{method},{seed},{},{},{}", c.episodes, c.g_ave, c.updates)?;
        }
        f.flush()
    }
}

/// Reads the points of a `curve.csv` that [`Curve::write_csv`] wrote (one method and seed).
pub fn read_csv(path: &Path) -> Result<Vec<CurvePoint>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let mut lines = text.lines();
    if lines.next() != Some("method,seed,episodes,g_ave,updates") {
        return Err(format!("{}: not a curve (header method,seed,episodes,g_ave,updates)", path.display()));
    }
    lines
        .enumerate()
        .filter(|(_, l)| !l.is_empty())
        .map(|(i, l)| {
            let f: Vec<&str> = l.split(',').collect();
            let bad = || format!("{} line {}: {l}", path.display(), i + 2);
            match f.as_slice() {
                [_, _, e, g, u] => Ok(CurvePoint {
                    episodes: e.parse().map_err(|_| bad())?,
                    g_ave: g.parse().map_err(|_| bad())?,
                    updates: u.parse().map_err(|_| bad())?,
                }),
                _ => Err(bad()),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_per_hundred_episodes_and_a_partial_last_block() {
        let mut c = Curve::default();
        for i in 0..250 {
            c.push(if i < 100 { -2.0 } else { -1.0 }, i);
        }
        assert_eq!(c.points().len(), 2);
        assert_eq!(c.points()[0], CurvePoint { episodes: 100, g_ave: -2.0, updates: 99 });
        c.close(7);
        assert_eq!(c.points()[2], CurvePoint { episodes: 250, g_ave: -1.0, updates: 7 });
        c.close(8);
        assert_eq!(c.points().len(), 3, "closing an empty block adds nothing");
    }

    #[test]
    fn survives_a_checkpoint() {
        let mut c = Curve::default();
        (0..130).for_each(|i| c.push(-(i as f64), i));
        let mut ck = Checkpoint::new();
        c.save(&mut ck);
        assert_eq!(Curve::load(&ck, 0).unwrap(), c);
    }
}
