//! Learner updates per second of each method at batch 32, against the machine's FMA peak
//! (issues 3 and 14): `cargo bench -p learner --bench updates [-- --json] [-- --rounds N] [-- FILTER]`.
//!
//! First the FMA peak of one core (`nn::peak`), then per case: the method trains in
//! process for 600 episodes (18,000 transitions and updates), so that its buffers,
//! priorities and networks are in a state training really meets (D1 of CACER-DP holds the
//! positive-delta transitions, the actor's batches D' are their real size; Adam is past
//! step 16,600, where its v correction becomes exactly 1, as it is for 99 % of the paper's
//! 1.5 M updates, see `nn::adam`); then rounds of updates, each
//! about half a second, interleaved across the cases so that a change in the machine's load
//! hits all of them alike. Reported: the median round's updates/s, the products' FLOPs per
//! update (counted by `nn::flops` on every thread) and the fraction of the peak (of one core
//! for one thread, of two for two). CACLA has no replay: its iteration is one online update
//! on one transition.

use learner::{LearnerConfig, Method, MethodKind, TrainOptions, Trainer};
use simulator::SimConfig;
use std::time::{Duration, Instant};

/// Episodes of in-process training before a case is timed.
const WARM_UP_EPISODES: u64 = 600;

struct Case {
    kind: MethodKind,
    threads: usize,
    trainer: Trainer,
    rates: Vec<f64>,
    flops: Vec<f64>,
    /// Split jobs posted to the helper thread, and how many of them the caller took back.
    jobs: (u64, u64),
}

/// What the command line asks: JSON or a table, rounds, and a filter word.
struct Args {
    json: bool,
    rounds: usize,
    filter: Option<String>,
}

fn main() {
    let args = parse_args();
    let peak = nn::peak::measure(Duration::from_millis(500), 5);
    nn::flops::start_counting();
    let mut cases = warm_up(args.filter.as_deref());
    for _ in 0..args.rounds {
        for c in &mut cases {
            time_round(c);
        }
    }
    report(&cases, &peak, args.json);
}

fn parse_args() -> Args {
    let args: Vec<String> = std::env::args().collect();
    let json = args.iter().any(|a| a == "--json");
    let rounds = args
        .iter()
        .position(|a| a == "--rounds")
        .and_then(|i| args.get(i + 1))
        .map(|v| v.parse::<usize>().expect("--rounds takes a count"))
        .unwrap_or(5);
    // `cargo bench` passes `--bench`; a filter word picks cases by name.
    let filter = args.iter().skip(1).find(|a| !a.starts_with("--") && a.parse::<usize>().is_err()).cloned();
    Args { json, rounds, filter }
}

/// Every case the filter picks, trained in process for the warm-up episodes.
fn warm_up(filter: Option<&str>) -> Vec<Case> {
    [
        (MethodKind::Cacla, 1),
        (MethodKind::Cacer, 1),
        (MethodKind::Cacer, 2),
        (MethodKind::CacerP, 1),
        (MethodKind::CacerP, 2),
        (MethodKind::CacerDp, 1),
        (MethodKind::CacerDp, 2),
        (MethodKind::Ddpg, 1),
        (MethodKind::Ddpg, 2),
    ]
    .into_iter()
    .filter(|(k, t)| filter.is_none_or(|f| name(*k, *t).contains(f)))
    .map(|(kind, threads)| {
        let cfg = LearnerConfig { threads, ..Default::default() };
        let mut trainer =
            Trainer::new(SimConfig::default(), cfg, TrainOptions::new(kind, WARM_UP_EPISODES, 1, 1)).unwrap();
        trainer.run(&mut |_| {});
        Case { kind, threads, trainer, rates: Vec::new(), flops: Vec::new(), jobs: (0, 0) }
    })
    .collect()
}

/// One round of one case: about half a second of updates (CACLA: online updates on one
/// transition), its rate, FLOPs per update and the helper thread's jobs.
fn time_round(c: &mut Case) {
    let sample = replay::Transition {
        z: &[50.0, 10.0, 0.1, 0.05, 0.0, 0.1],
        action: 0.2,
        reward: -3.0,
        z_next: &[51.0, 9.0, 0.1, 0.1, 0.0, 0.0],
    };
    let s = c.trainer.schedule();
    let m = c.trainer.method_mut();
    let one = |m: &mut dyn Method| {
        if c.kind == MethodKind::Cacla {
            m.insert(sample, &s);
        } else {
            m.update(&s).expect("buffers hold a batch");
        }
    };
    // Warm the caches, then count.
    for _ in 0..20 {
        one(m);
    }
    let (start, flops0, jobs0) = (Instant::now(), nn::flops::product_flops(), nn::pair::job_counts());
    let mut n = 0u64;
    while start.elapsed() < Duration::from_millis(500) {
        for _ in 0..10 {
            one(m);
        }
        n += 10;
    }
    let secs = start.elapsed().as_secs_f64();
    c.rates.push(n as f64 / secs);
    c.flops.push((nn::flops::product_flops() - flops0) as f64 / n as f64);
    let jobs = nn::pair::job_counts();
    c.jobs.0 += jobs.0 - jobs0.0;
    c.jobs.1 += jobs.1 - jobs0.1;
}

/// The table (or one JSON object): each case's median round against the peak.
fn report(cases: &[Case], peak: &nn::peak::Peak, json: bool) {
    let gflops = peak.flops_per_second / 1e9;
    if !json {
        println!("FMA peak: {gflops:.1} GFLOP/s per core ({} lanes)", peak.lanes);
        println!(
            "{:<18} {:>12} {:>14} {:>10} {:>9} {:>14}",
            "case", "updates/s", "MFLOP/update", "GFLOP/s", "% peak", "taken back"
        );
    }
    let mut rows = Vec::new();
    for c in cases {
        let rate = median(&c.rates);
        let flops = median(&c.flops);
        let achieved = rate * flops / 1e9;
        let share = achieved / (gflops * c.threads as f64) * 100.0;
        let case = name(c.kind, c.threads);
        if json {
            rows.push(format!(
                "{{\"case\":\"{case}\",\"jobs_posted\":{},\"jobs_taken_back\":{},\"updates_per_second\":{rate:.1},\"mflop_per_update\":{:.3},\"gflops\":{achieved:.2},\"percent_of_peak\":{share:.1},\"rounds\":{:?}}}",
                c.jobs.0,
                c.jobs.1,
                flops / 1e6,
                c.rates.iter().map(|r| r.round()).collect::<Vec<_>>()
            ));
        } else {
            let back = if c.jobs.0 == 0 {
                "-".to_string()
            } else {
                format!("{:.1}%", c.jobs.1 as f64 / c.jobs.0 as f64 * 100.0)
            };
            println!("{case:<18} {rate:>12.0} {:>14.2} {achieved:>10.1} {share:>8.1}% {back:>14}", flops / 1e6);
        }
    }
    if json {
        println!("{{\"peak_gflops\":{gflops:.2},\"lanes\":{},\"cases\":[{}]}}", peak.lanes, rows.join(","));
    }
}

fn name(kind: MethodKind, threads: usize) -> String {
    format!("{}_threads{threads}", kind.name())
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}
