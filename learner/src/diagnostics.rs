//! What the CACER family's actor batches say about the explored action (issue 23).
//!
//! CACLA's rule (Eq. 8 over D') moves Act(z) toward an explored action a only when its TD
//! error delta > 0. If delta carried the action's worth, it would move with a - Act(z) in
//! the direction that pays; under the heading noise it may say more about the disturbance
//! drawn. [`ActorBatchStats`] gathers, over the actor's batches (D1 for CACER-DP, the one
//! batch for CACER and CACER-P), the moments of x = a - Act(z) against delta as the batch's
//! TD errors are computed, so that their correlation can be reported per training block.
//! Recording only reads the networks (one more actor forward pass over the batch, into a
//! workspace of its own): a run with it on trains the same bits as one without.

use nn::{Mlp, Workspace};

/// Running sums for one Pearson correlation of x against y.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Moments {
    /// Pairs seen.
    pub n: u64,
    sx: f64,
    sy: f64,
    sxx: f64,
    syy: f64,
    sxy: f64,
}

impl Moments {
    /// Adds one pair.
    pub fn add(&mut self, x: f64, y: f64) {
        self.n += 1;
        self.sx += x;
        self.sy += y;
        self.sxx += x * x;
        self.syy += y * y;
        self.sxy += x * y;
    }

    /// Adds every pair of `other`.
    pub fn merge(&mut self, other: &Moments) {
        self.n += other.n;
        self.sx += other.sx;
        self.sy += other.sy;
        self.sxx += other.sxx;
        self.syy += other.syy;
        self.sxy += other.sxy;
    }

    /// Pearson's r, or None with fewer than 3 pairs or a constant side.
    pub fn correlation(&self) -> Option<f64> {
        if self.n < 3 {
            return None;
        }
        let n = self.n as f64;
        let cov = self.sxy / n - (self.sx / n) * (self.sy / n);
        let vx = self.sxx / n - (self.sx / n).powi(2);
        let vy = self.syy / n - (self.sy / n).powi(2);
        (vx > 0.0 && vy > 0.0).then(|| (cov / (vx * vy).sqrt()).clamp(-1.0, 1.0))
    }

    /// The 95 % interval of r by Fisher's z (pairs taken as independent), or None as
    /// [`Moments::correlation`].
    pub fn interval95(&self) -> Option<(f64, f64)> {
        let r = self.correlation()?;
        if self.n < 4 {
            return None;
        }
        let z = r.clamp(-0.999_999, 0.999_999).atanh();
        let h = 1.959_964 / ((self.n - 3) as f64).sqrt();
        Some(((z - h).tanh(), (z + h).tanh()))
    }
}

/// What the actor's batches held since the stats were last taken.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActorBatchStats {
    /// Actor batches seen.
    pub batches: u64,
    /// Rows with delta > 0 (those the actor moves toward, D').
    pub positive: u64,
    /// x = a - Act(z) against delta.
    pub signed: Moments,
    /// x = |a - Act(z)| against delta.
    pub distance: Moments,
}

impl ActorBatchStats {
    /// Adds one batch: `z` normalised (the actor's inputs per row), the actions taken and
    /// their TD errors.
    /// `ws` is the recorder's own scratch, so that nothing the update caches is disturbed.
    pub fn add_batch(&mut self, actor: &Mlp, z: &[f32], action: &[f32], delta: &[f32], ws: &mut Workspace) {
        let n = delta.len();
        if n == 0 {
            return;
        }
        let mu = actor.forward(z, n, ws);
        self.batches += 1;
        for ((&a, &m), &d) in action.iter().zip(mu).zip(delta) {
            let x = (a - m) as f64;
            self.signed.add(x, d as f64);
            self.distance.add(x.abs(), d as f64);
            self.positive += (d > 0.0) as u64;
        }
    }

    /// Adds everything of `other`.
    pub fn merge(&mut self, other: &ActorBatchStats) {
        self.batches += other.batches;
        self.positive += other.positive;
        self.signed.merge(&other.signed);
        self.distance.merge(&other.distance);
    }
}

/// A recorder a method keeps: off until switched on, then one forward pass per batch.
#[derive(Default)]
pub struct ActorBatchRecorder {
    stats: Option<ActorBatchStats>,
    ws: Workspace,
}

impl ActorBatchRecorder {
    /// Starts (or stops) recording from the next batch on.
    pub fn set(&mut self, on: bool) {
        self.stats = on.then(|| self.stats.unwrap_or_default());
    }

    /// Records one batch if recording is on.
    pub fn add(&mut self, actor: &Mlp, z: &[f32], action: &[f32], delta: &[f32]) {
        if let Some(s) = self.stats.as_mut() {
            s.add_batch(actor, z, action, delta, &mut self.ws);
        }
    }

    /// What was recorded since the last take (None while off), and starts afresh.
    pub fn take(&mut self) -> Option<ActorBatchStats> {
        self.stats.as_mut().map(std::mem::take)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pearson_of_hand_computed_pairs() {
        let mut m = Moments::default();
        for (x, y) in [(1.0, 2.0), (2.0, 4.0), (3.0, 6.0)] {
            m.add(x, y);
        }
        assert!((m.correlation().unwrap() - 1.0).abs() < 1e-12);
        let mut m = Moments::default();
        // x = -1, 0, 1 against y = 1, 0, 1: covariance 0.
        for (x, y) in [(-1.0, 1.0), (0.0, 0.0), (1.0, 1.0)] {
            m.add(x, y);
        }
        assert!(m.correlation().unwrap().abs() < 1e-12);
        // x = 1, 2, 3, 4 against y = 1, 3, 2, 4: r = 0.8 by hand.
        let mut m = Moments::default();
        for (x, y) in [(1.0, 1.0), (2.0, 3.0), (3.0, 2.0), (4.0, 4.0)] {
            m.add(x, y);
        }
        assert!((m.correlation().unwrap() - 0.8).abs() < 1e-12);
        let (lo, hi) = m.interval95().unwrap();
        assert!(lo < 0.8 && 0.8 < hi && lo > -1.0 && hi < 1.0);
        assert_eq!(Moments::default().correlation(), None);
        let mut flat = Moments::default();
        for x in [1.0, 2.0, 3.0] {
            flat.add(x, 5.0);
        }
        assert_eq!(flat.correlation(), None);
    }

    #[test]
    fn merge_is_the_same_as_adding_everything() {
        let (mut a, mut b, mut all) = (Moments::default(), Moments::default(), Moments::default());
        for i in 0..10 {
            let (x, y) = (i as f64, (i * i) as f64 % 7.0);
            if i < 4 {
                a.add(x, y)
            } else {
                b.add(x, y)
            }
            all.add(x, y);
        }
        a.merge(&b);
        assert!((a.correlation().unwrap() - all.correlation().unwrap()).abs() < 1e-12);
    }

    #[test]
    fn the_recorder_is_off_until_set_and_take_starts_afresh() {
        use rand::SeedableRng;
        let net = Mlp::new(nn::MlpSpec::deep(6, nn::Activation::Tanh), &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let mut r = ActorBatchRecorder::default();
        let z = [0.1f32; 12];
        r.add(&net, &z, &[0.5, -0.5], &[1.0, -1.0]);
        assert_eq!(r.take(), None);
        r.set(true);
        r.add(&net, &z, &[0.5, -0.5], &[1.0, -1.0]);
        let s = r.take().unwrap();
        assert_eq!((s.batches, s.positive, s.signed.n), (1, 1, 2));
        assert_eq!(r.take().unwrap().batches, 0);
    }
}
