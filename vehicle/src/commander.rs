//! The safe default for link loss: wings level until the vehicle is heard again.

/// Anything that can say whether the vehicle is currently heard (the real link, or a test double).
pub trait LinkStatus {
    fn link_alive(&self) -> bool;
}

impl<T: LinkStatus + ?Sized> LinkStatus for &T {
    fn link_alive(&self) -> bool {
        (**self).link_alive()
    }
}

impl<T: LinkStatus + ?Sized> LinkStatus for std::sync::Arc<T> {
    fn link_alive(&self) -> bool {
        (**self).link_alive()
    }
}

/// Chooses the roll to command each control step.
///
/// While the link is alive it passes the policy's roll through; when the link is lost (our picture of
/// the aircraft is stale, so the policy is flying blind) it commands 0 rad, wings level, and it resumes
/// the policy's roll as soon as the link is back. A missing (None) or non-finite policy roll also gives
/// wings level. There is no latching: recovery is immediate on the first step the link is alive.
#[derive(Debug)]
pub struct RollCommander<L> {
    link: L,
    failsafe: bool,
    losses: u64,
}

impl<L: LinkStatus> RollCommander<L> {
    pub fn new(link: L) -> Self {
        // Until the vehicle is first heard we are in failsafe; that start is not counted as a loss.
        RollCommander { link, failsafe: true, losses: 0 }
    }

    /// The roll setpoint in rad for this step.
    pub fn command(&mut self, policy_roll: Option<f64>) -> f64 {
        let alive = self.link.link_alive();
        if !alive && !self.failsafe {
            self.losses += 1;
        }
        self.failsafe = !alive;
        match policy_roll {
            Some(roll) if alive && roll.is_finite() => roll,
            _ => 0.0,
        }
    }

    /// True when the last [`command`](Self::command) found the link lost.
    pub fn failsafe_active(&self) -> bool {
        self.failsafe
    }

    /// How many times the link went from alive to lost, as seen by `command`.
    pub fn link_losses(&self) -> u64 {
        self.losses
    }

    pub fn link(&self) -> &L {
        &self.link
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;
    use std::time::Duration;

    /// A link driven by a fake clock: alive while the last message is younger than the timeout.
    struct FakeLink {
        now: Cell<Duration>,
        last_heard: Cell<Option<Duration>>,
        timeout: Duration,
    }

    impl FakeLink {
        fn advance(&self, dt_ms: u64, heard: bool) {
            self.now.set(self.now.get() + Duration::from_millis(dt_ms));
            if heard {
                self.last_heard.set(Some(self.now.get()));
            }
        }
    }

    impl LinkStatus for FakeLink {
        fn link_alive(&self) -> bool {
            self.last_heard.get().is_some_and(|t| self.now.get() - t < self.timeout)
        }
    }

    #[test]
    fn wings_level_on_loss_and_policy_on_recovery() {
        let link =
            FakeLink { now: Cell::new(Duration::ZERO), last_heard: Cell::new(None), timeout: Duration::from_secs(2) };
        let mut cmd = RollCommander::new(&link);
        // Never heard: wings level.
        assert_eq!(cmd.command(Some(0.4)), 0.0);
        assert!(cmd.failsafe_active());
        link.advance(100, true);
        assert_eq!(cmd.command(Some(0.4)), 0.4);
        assert!(!cmd.failsafe_active());
        // Silence shorter than the timeout keeps the policy in charge.
        for _ in 0..19 {
            link.advance(100, false);
            assert_eq!(cmd.command(Some(-0.3)), -0.3);
        }
        // At the timeout the link is lost.
        link.advance(100, false);
        assert_eq!(cmd.command(Some(-0.3)), 0.0);
        assert!(cmd.failsafe_active());
        link.advance(5000, false);
        assert_eq!(cmd.command(Some(0.7)), 0.0);
        // First message back: the policy's roll again.
        link.advance(10, true);
        assert_eq!(cmd.command(Some(0.7)), 0.7);
        assert!(!cmd.failsafe_active());
        assert_eq!(cmd.link_losses(), 1, "not heard at start is not a loss");
    }

    #[test]
    fn missing_or_bad_policy_roll_is_wings_level() {
        let link = FakeLink {
            now: Cell::new(Duration::ZERO),
            last_heard: Cell::new(Some(Duration::ZERO)),
            timeout: Duration::from_secs(1),
        };
        let mut cmd = RollCommander::new(&link);
        assert_eq!(cmd.command(None), 0.0);
        assert_eq!(cmd.command(Some(f64::NAN)), 0.0);
        assert_eq!(cmd.command(Some(f64::INFINITY)), 0.0);
        assert!(!cmd.failsafe_active(), "a policy gap is not a link loss");
    }
}
