//! Where every follower's transitions went: made, taken by the learner, dropped by a full
//! outbox, or lost with a process that died.

use follower_process::FollowerReport;
use learner_process::LearnerReport;

/// One follower process of the run.
#[derive(Debug, Clone)]
pub(super) struct FollowerProcess {
    pub(super) follower: u32,
    pub(super) sender: u64,
    /// Seconds into the run when it died (None: it ran to the end).
    pub(super) died_at_s: Option<f64>,
}

/// Where one follower's transitions went, over all of its processes.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub(super) struct FollowerAccount {
    pub(super) follower: u32,
    /// Made: by the processes that reported, and (as far as the learner saw them numbered)
    /// by those that died.
    pub(super) sent: u64,
    /// Taken by the learner (inserted, or refused and counted).
    pub(super) taken: u64,
    /// Dropped because an outbox was full.
    pub(super) dropped: u64,
    /// Not taken when its last process exited.
    pub(super) untaken_at_exit: u64,
    /// Numbered by a process that died but never taken (they died with it).
    pub(super) lost_with_killed_processes: u64,
    /// Processes of this follower that died.
    pub(super) died: u32,
}

/// Each follower's account from the reports of its processes that finished and, for those
/// that died, the learner's count of what it took from them. Processes that went on from an
/// outbox file share their predecessor's sender number: the last one's report speaks for
/// all of them (what it numbered counts every transition of the sender).
pub(super) fn account(
    procs: &[FollowerProcess],
    reports: &[FollowerReport],
    learner: &LearnerReport,
) -> Vec<FollowerAccount> {
    let mut out: Vec<FollowerAccount> = Vec::new();
    let mut senders: Vec<(u32, u64)> = Vec::new();
    for p in procs {
        if !senders.contains(&(p.follower, p.sender)) {
            senders.push((p.follower, p.sender));
        }
    }
    // A process that found its file unusable drew a sender of its own.
    for r in reports {
        if !senders.iter().any(|&(_, s)| s == r.sender) {
            senders.push((r.follower, r.sender));
        }
    }
    for (k, sender) in senders {
        if !out.iter().any(|a| a.follower == k) {
            out.push(FollowerAccount { follower: k, ..Default::default() });
        }
        let a = out.iter_mut().find(|a| a.follower == k).expect("pushed above");
        let learned = learner.senders.iter().find(|s| s.sender == sender).copied().unwrap_or_default();
        a.taken += learned.taken;
        a.died += procs.iter().filter(|p| p.sender == sender && p.died_at_s.is_some()).count() as u32;
        match reports.iter().find(|r| r.sender == sender) {
            Some(r) => {
                // (A report of before outbox files: what it made is what it numbered.)
                a.sent += r.transitions_numbered.max(r.transitions_sent);
                a.dropped += r.transitions_dropped + r.outbox_file_dropped;
                // What the learner took is its own count; the follower's last acknowledgement
                // may be older than the learner's last takes.
                a.untaken_at_exit += match learner.senders.iter().any(|s| s.sender == sender) {
                    true => r.transitions_numbered.max(r.transitions_sent).saturating_sub(learned.taken),
                    false => r.transitions_untaken,
                };
            }
            None => {
                // Died, and no process went on from its file: the learner saw how many it
                // had numbered.
                a.sent += learned.numbered;
                a.lost_with_killed_processes += learned.numbered.saturating_sub(learned.taken);
            }
        }
    }
    out.sort_by_key(|a| a.follower);
    out
}
