//! Many followers in the leader's plane (`../shared/SPEC-FLOCK.md`): what a follower sees of
//! its neighbours, the separation term of its reward, and the separation checks at every
//! RK4 substep (collisions, losses of separation, the smallest distance).
//!
//! Positions are the fleet's structure of arrays: index 0 is the leader, 1..=N the
//! followers (UAV ids).

use crate::angles::wrap;
use crate::config::FlockConfig;
use std::f64::consts::PI;

/// Values per neighbour slot (defined beside the configuration, which sizes the observation).
pub use crate::config::SLOT_WIDTH;

/// The scale of a slot's distances (SPEC.md's z1, z2 scale).
const SLOT_METRES: f64 = 100.0;

/// SPEC-FLOCK.md's parameters in the units the model computes in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlockParams {
    pub d_col: f64,
    pub d_safe: f64,
    pub r_sense: f64,
    pub neighbours: usize,
    pub c_sep: f64,
}

impl FlockParams {
    pub fn new(cfg: &FlockConfig) -> Self {
        FlockParams {
            d_col: cfg.d_col_m,
            d_safe: cfg.d_safe_m,
            r_sense: cfg.r_sense_m,
            neighbours: cfg.neighbours as usize,
            c_sep: cfg.c_sep,
        }
    }
}

/// What the slots need of every UAV: position, heading, roll.
#[derive(Debug, Clone, Copy)]
pub struct Uavs<'a> {
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub psi: &'a [f64],
    pub phi: &'a [f64],
}

/// UAV `me`'s whole observation in one plane: Eq. 2's z, then its neighbour slots
/// ([`neighbour_slots`]), 6 + 5 k values. Every place that flies one plane builds it here.
pub fn observation(z: &[f64; 6], u: Uavs<'_>, me: usize, p: &FlockParams) -> Vec<f64> {
    let mut out = vec![0.0; 6 + SLOT_WIDTH * p.neighbours];
    out[..6].copy_from_slice(z);
    neighbour_slots(u, me, p, &mut out[6..]);
    out
}

/// SPEC-FLOCK.md's observation beyond z: the k nearest other followers of UAV `me` within
/// R_sense, nearest first (ties by id), each slot (1, dx / 100, dy / 100, wrap(psi_j -
/// psi_i) / pi, phi_j / pi) with (dx, dy) rotated into `me`'s heading frame (forward, left),
/// as Eq. 2 rotates into the leader's; empty slots all zeros. `out` holds 5 k values.
pub fn neighbour_slots(u: Uavs<'_>, me: usize, p: &FlockParams, out: &mut [f64]) {
    let k = p.neighbours;
    assert_eq!(out.len(), SLOT_WIDTH * k, "neighbour slots: {} values for k = {k}", out.len());
    out.fill(0.0);
    // The k nearest as (d^2, id), kept sorted by insertion: k is small (<= 8).
    let mut best = [(f64::INFINITY, usize::MAX); crate::config::MAX_NEIGHBOURS as usize];
    let best = &mut best[..k];
    let (xi, yi) = (u.x[me], u.y[me]);
    let reach = p.r_sense * p.r_sense;
    // The k-th best so far, in a register: most UAVs fail this one test (iterators, not
    // indices, so that the loop has no bounds checks).
    let mut kth = f64::INFINITY;
    for (j, (x, y)) in u.x.iter().zip(u.y).enumerate().skip(1) {
        let (dx, dy) = (x - xi, y - yi);
        let d2 = dx * dx + dy * dy;
        // Ids rise through the loop, so a tie keeps the lower id first.
        if d2 >= kth || d2 > reach || j == me {
            continue;
        }
        let mut at = k - 1;
        while at > 0 && best[at - 1].0 > d2 {
            best[at] = best[at - 1];
            at -= 1;
        }
        best[at] = (d2, j);
        kth = best[k - 1].0;
    }
    write_slots(u, me, best, out);
}

/// Writes UAV `me`'s slots for `best` (its nearest as (d^2, id), nearest first; id
/// usize::MAX ends them) into `out`, already zeroed: (1, dx / 100, dy / 100, wrap(psi_j -
/// psi_i) / pi, phi_j / pi) with (dx, dy) in `me`'s heading frame (forward, left).
fn write_slots(u: Uavs<'_>, me: usize, best: &[(f64, usize)], out: &mut [f64]) {
    let (xi, yi) = (u.x[me], u.y[me]);
    let (s, c) = crate::trig::sin_cos(u.psi[me]);
    for (slot, &(_, j)) in out.chunks_exact_mut(SLOT_WIDTH).zip(best) {
        if j == usize::MAX {
            break;
        }
        let (dx, dy) = (u.x[j] - xi, u.y[j] - yi);
        slot[0] = 1.0;
        slot[1] = (c * dx + s * dy) / SLOT_METRES;
        slot[2] = (-s * dx + c * dy) / SLOT_METRES;
        slot[3] = wrap(u.psi[j] - u.psi[me]) / PI;
        slot[4] = u.phi[j] / PI;
    }
}

/// One UAV's share of the separation term: (1 - d / d_safe)^2 for d^2 < d_safe^2.
#[inline(always)]
fn closeness(d2: f64, d_safe: f64) -> f64 {
    let t = 1.0 - d2.sqrt() / d_safe;
    t * t
}

/// SPEC-FLOCK.md's separation term for UAV `me`: c_sep sum over every other UAV (leader
/// included) closer than d_safe of (1 - d / d_safe)^2. The reward is g - this.
pub fn separation_penalty(x: &[f64], y: &[f64], me: usize, p: &FlockParams) -> f64 {
    let mut sum = 0.0;
    let (xi, yi, safe2) = (x[me], y[me], p.d_safe * p.d_safe);
    for (j, (xj, yj)) in x.iter().zip(y).enumerate() {
        let (dx, dy) = (xj - xi, yj - yi);
        let d2 = dx * dx + dy * dy;
        if d2 < safe2 && j != me {
            sum += closeness(d2, p.d_safe);
        }
    }
    p.c_sep * sum
}

/// Every follower's k nearest neighbours and its separation term at one instant, found in
/// one pass over the N (N + 1) / 2 pairs instead of a scan over every other UAV per follower
/// for each ([`neighbour_slots`], [`separation_penalty`]: 2 N^2 distances). Gives their bits:
/// a follower meets the others in ascending id in this pass too, so its slots keep ties in
/// the same order and its term sums in the same order.
#[derive(Debug, Clone, Default)]
pub struct Neighbourhood {
    k: usize,
    /// Per UAV its k best as (d^2, id), nearest first; unused entries (inf, usize::MAX).
    nearest: Vec<(f64, usize)>,
    /// Per UAV the d^2 below which another UAV enters its slots: the k-th best so far, or
    /// just above R_sense^2 while slots are free (one comparison per side of a pair).
    admit: Vec<f64>,
    /// Per UAV SPEC-FLOCK.md's separation term (c_sep included).
    penalty: Vec<f64>,
}

/// The squared distance of UAVs i and j, rounded as every loop here rounds it (so that a
/// bound computed from it holds to the bit).
fn distance2(x: &[f64], y: &[f64], i: usize, j: usize) -> f64 {
    let (dx, dy) = (x[j] - x[i], y[j] - y[i]);
    dx * dx + dy * dy
}

/// Inserts (d2, id) into `best` (sorted, nearest first; a tie keeps the earlier, lower id)
/// and returns the new admission bound: the k-th best once all k are taken, else `bound`.
fn admit_into(best: &mut [(f64, usize)], d2: f64, id: usize, bound: f64) -> f64 {
    let k = best.len();
    let mut at = k - 1;
    while at > 0 && best[at - 1].0 > d2 {
        best[at] = best[at - 1];
        at -= 1;
    }
    best[at] = (d2, id);
    if best[k - 1].1 != usize::MAX { best[k - 1].0 } else { bound }
}

impl Neighbourhood {
    /// Finds every UAV's neighbours and term in `x`, `y` (index 0 the leader: never a slot,
    /// but in every follower's term).
    pub fn find(&mut self, x: &[f64], y: &[f64], p: &FlockParams) {
        let (n, k) = (x.len(), p.neighbours);
        assert!(y.len() == n && k >= 1, "neighbourhood: {n} x, {} y, k = {k}", y.len());
        let reach2 = p.r_sense * p.r_sense;
        // A follower's k neighbours of the last search, where they are now, bound its k-th
        // nearest from above: only UAVs as near can be among its k (d^2 < next_up(b) is
        // d^2 <= b; with b = R^2 the scan's reach test). Few are admitted and pushed out
        // again, and the order of admission does not change the k found.
        let admit = &mut self.admit;
        admit.clear();
        admit.resize(n, reach2.next_up());
        if self.k == k && self.nearest.len() == n * k {
            for (i, (bound, last)) in admit.iter_mut().zip(self.nearest.chunks_exact(k)).enumerate().skip(1) {
                if last.iter().all(|&(_, j)| j < n) {
                    let far = last.iter().map(|&(_, j)| distance2(x, y, i, j)).fold(0.0, f64::max);
                    *bound = far.min(reach2).next_up();
                }
            }
        }
        admit[0] = f64::NEG_INFINITY; // the leader has no slots
        self.k = k;
        self.nearest.clear();
        self.nearest.resize(n * k, (f64::INFINITY, usize::MAX));
        self.penalty.clear();
        self.penalty.resize(n, 0.0);
        self.pass(x, y, p.d_safe);
        for s in &mut self.penalty {
            *s *= p.c_sep;
        }
    }

    /// [`Neighbourhood::pairs`] on the AVX2 build where the CPU has it (as `Fleet::fly`).
    fn pass(&mut self, x: &[f64], y: &[f64], d_safe: f64) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { self.pairs_avx2(x, y, d_safe) };
                return;
            }
        }
        self.pairs(x, y, d_safe);
    }

    /// [`Neighbourhood::pairs`] compiled for AVX2: four pairs' distances at once (sub, mul
    /// and add only, no fused multiply-add: the same bits as the portable build).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn pairs_avx2(&mut self, x: &[f64], y: &[f64], d_safe: f64) {
        self.pairs(x, y, d_safe);
    }

    /// The pass of [`Neighbourhood::find`] over every pair i < j, in ascending i then j:
    /// each UAV's term sums over the others in ascending id, and its slots admit them in
    /// that order. Four pairs at a time are first tested together: most are neither near
    /// enough for a slot of either UAV nor within d_safe, and only a group with one that is
    /// goes pair by pair. Sums the shares (1 - d / d_safe)^2, without c_sep.
    #[inline(always)]
    fn pairs(&mut self, x: &[f64], y: &[f64], d_safe: f64) {
        let (admit, nearest, sums, k) = (&mut self.admit, &mut self.nearest, &mut self.penalty, self.k);
        let safe2 = d_safe * d_safe;
        const GROUP: usize = 4;
        let n = x.len();
        for i in 0..n {
            let (xi, yi) = (x[i], y[i]);
            let mut j = i + 1;
            while j < n {
                let end = (j + GROUP).min(n);
                if end - j == GROUP {
                    let lim = admit[i].max(safe2);
                    let (gx, gy, ga) = (&x[j..end], &y[j..end], &admit[j..end]);
                    let mut near = false;
                    for t in 0..GROUP {
                        let (dx, dy) = (gx[t] - xi, gy[t] - yi);
                        near |= dx * dx + dy * dy < lim.max(ga[t]);
                    }
                    if !near {
                        j = end;
                        continue;
                    }
                }
                for j in j..end {
                    let (dx, dy) = (x[j] - xi, y[j] - yi);
                    let d2 = dx * dx + dy * dy;
                    if d2 >= admit[i].max(admit[j]).max(safe2) {
                        continue;
                    }
                    if d2 < safe2 {
                        let t = closeness(d2, d_safe);
                        sums[i] += t;
                        sums[j] += t;
                    }
                    // The leader (i = 0, admit -inf) is never a slot; j > i is a follower.
                    if d2 < admit[i] {
                        admit[i] = admit_into(&mut nearest[i * k..(i + 1) * k], d2, j, admit[i]);
                    }
                    if i > 0 && d2 < admit[j] {
                        admit[j] = admit_into(&mut nearest[j * k..(j + 1) * k], d2, i, admit[j]);
                    }
                }
                j = end;
            }
        }
    }

    /// UAV `me`'s slots ([`neighbour_slots`]' values) from the UAVs it was found among.
    pub fn slots(&self, u: Uavs<'_>, me: usize, out: &mut [f64]) {
        let k = self.k;
        assert_eq!(out.len(), SLOT_WIDTH * k, "neighbour slots: {} values for k = {k}", out.len());
        out.fill(0.0);
        write_slots(u, me, &self.nearest[me * k..(me + 1) * k], out);
    }

    /// UAV `me`'s separation term ([`separation_penalty`]'s value).
    pub fn penalty(&self, me: usize) -> f64 {
        self.penalty[me]
    }
}

/// The distance from UAV `me` to the nearest other UAV (leader included); infinite alone.
pub fn nearest_distance(x: &[f64], y: &[f64], me: usize) -> f64 {
    let mut d2 = f64::INFINITY;
    for j in 0..x.len() {
        if j != me {
            let (dx, dy) = (x[j] - x[me], y[j] - y[me]);
            d2 = d2.min(dx * dx + dy * dy);
        }
    }
    d2.sqrt()
}

/// SPEC-FLOCK.md's counts over the substeps flown so far (the measures of a flock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeparationStats {
    /// (pair, substep) with d < d_col, over every pair of UAVs (leader included).
    pub collisions: u64,
    /// Follower-substeps whose nearest other UAV was closer than d_safe.
    pub los_follower_substeps: u64,
    /// Follower-substeps checked.
    pub follower_substeps: u64,
    /// The smallest pair distance seen (m); infinite with fewer than two UAVs.
    pub min_separation: f64,
}

impl Default for SeparationStats {
    fn default() -> Self {
        SeparationStats { collisions: 0, los_follower_substeps: 0, follower_substeps: 0, min_separation: f64::INFINITY }
    }
}

/// The check run after every RK4 substep: a sweep over the UAVs sorted by x (the order
/// barely changes between substeps, so an insertion sort is nearly linear), pairs farther
/// apart in x than max(d_safe, the closest pair so far) skipped.
#[derive(Debug, Clone, Default)]
pub struct SeparationCheck {
    /// UAV ids in x order, as of the last substep checked.
    order: Vec<usize>,
    /// Their positions in that order (the sweep reads memory in a row, not through ids).
    sorted_x: Vec<f64>,
    sorted_y: Vec<f64>,
    /// The closest pair of the last substep checked: its distance now bounds this
    /// substep's closest pair from the start of the sweep.
    last_closest: Option<(usize, usize)>,
    in_los: Vec<bool>,
    stats: SeparationStats,
    /// The closest pair since `start_period` (m).
    period_min: f64,
    /// With [`SeparationCheck::track_terms`]: per UAV the sum of (1 - d / d_safe)^2 over the
    /// UAVs within d_safe at the substep being checked, and its largest value this period.
    terms: Option<(Vec<f64>, Vec<f64>)>,
}

impl SeparationCheck {
    pub fn new(uavs: usize) -> Self {
        SeparationCheck {
            order: (0..uavs).collect(),
            sorted_x: vec![0.0; uavs],
            sorted_y: vec![0.0; uavs],
            last_closest: None,
            in_los: vec![false; uavs],
            stats: SeparationStats::default(),
            period_min: f64::INFINITY,
            terms: None,
        }
    }

    /// Also keeps every UAV's separation term at its worst substep of each period
    /// ([`SeparationCheck::period_worst_term`]): `flock.separation_term = "worst_substep"`.
    pub fn track_terms(&mut self) {
        let n = self.order.len();
        self.terms = Some((vec![0.0; n], vec![0.0; n]));
    }

    /// UAV `id`'s largest separation term (without c_sep) over the substeps since
    /// `start_period`; None unless [`SeparationCheck::track_terms`].
    pub fn period_worst_term(&self, id: usize) -> Option<f64> {
        self.terms.as_ref().map(|(_, worst)| worst[id])
    }

    pub fn stats(&self) -> SeparationStats {
        self.stats
    }

    /// Starts a control period: `period_min` forgets the last one.
    pub fn start_period(&mut self) {
        self.period_min = f64::INFINITY;
        if let Some((_, worst)) = &mut self.terms {
            worst.fill(0.0);
        }
    }

    /// The smallest pair distance over the substeps since `start_period` (m).
    pub fn period_min(&self) -> f64 {
        self.period_min
    }

    /// Checks one instant: every UAV's position in `x`, `y` (index 0 the leader).
    pub fn check(&mut self, x: &[f64], y: &[f64], p: &FlockParams) {
        let n = self.order.len();
        debug_assert!(x.len() >= n && y.len() >= n);
        let (order, xs, ys) = (&mut self.order, &mut self.sorted_x, &mut self.sorted_y);
        // Last substep's order, this substep's positions; then an insertion sort by x
        // (nearly sorted already: nearly linear).
        for ((id, sx), sy) in order.iter().zip(xs.iter_mut()).zip(ys.iter_mut()) {
            (*sx, *sy) = (x[*id], y[*id]);
        }
        for i in 1..n {
            let (id, xi, yi) = (order[i], xs[i], ys[i]);
            let mut at = i;
            while at > 0 && xs[at - 1] > xi {
                (order[at], xs[at], ys[at]) = (order[at - 1], xs[at - 1], ys[at - 1]);
                at -= 1;
            }
            (order[at], xs[at], ys[at]) = (id, xi, yi);
        }
        self.in_los.fill(false);
        let (col2, safe2) = (p.d_col * p.d_col, p.d_safe * p.d_safe);
        // The last closest pair's distance now: an upper bound on this substep's closest pair.
        let mut closest2 = self.last_closest.map_or(f64::INFINITY, |(i, j)| distance2(x, y, i, j));
        let mut closest = self.last_closest;
        // Pairs at least this far apart in x alone need no look: max(d_safe, closest so far)^2.
        let mut reach2 = closest2.max(safe2);
        for a in 0..n {
            let (xi, yi) = (xs[a], ys[a]);
            for (t, (xj, yj)) in xs[a + 1..].iter().zip(&ys[a + 1..]).enumerate() {
                let dx = xj - xi;
                // Sorted by x: every later UAV is at least this far away.
                if dx * dx >= reach2 {
                    break;
                }
                let dy = yj - yi;
                let d2 = dx * dx + dy * dy;
                // Most pairs in the band are neither the closest yet nor within d_safe.
                if d2 >= reach2 {
                    continue;
                }
                let (i, j) = (order[a], order[a + 1 + t]);
                if d2 < closest2 {
                    closest2 = d2;
                    closest = Some((i, j));
                }
                if d2 < safe2 {
                    self.in_los[i] = true;
                    self.in_los[j] = true;
                    self.stats.collisions += (d2 < col2) as u64;
                    if let Some((sum, _)) = &mut self.terms {
                        let t = closeness(d2, p.d_safe);
                        sum[i] += t;
                        sum[j] += t;
                    }
                }
                reach2 = closest2.max(safe2);
            }
        }
        if let Some((sum, worst)) = &mut self.terms {
            for (s, w) in sum.iter_mut().zip(worst.iter_mut()) {
                *w = w.max(*s);
                *s = 0.0;
            }
        }
        self.last_closest = closest;
        let followers = n.saturating_sub(1) as u64;
        self.stats.follower_substeps += followers;
        self.stats.los_follower_substeps += self.in_los[1..n.max(1)].iter().filter(|&&b| b).count() as u64;
        self.stats.min_separation = self.stats.min_separation.min(closest2.sqrt());
        self.period_min = self.period_min.min(closest2.sqrt());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(k: usize) -> FlockParams {
        FlockParams { d_col: 3.0, d_safe: 15.0, r_sense: 150.0, neighbours: k, c_sep: 100.0 }
    }

    #[test]
    fn slots_are_nearest_first_rotated_into_the_own_heading_and_empty_slots_are_zero() {
        // UAV 1 at the origin heading +90 deg (along +y). Follower 2 is 20 m along +y (20 m
        // ahead), follower 3 is 10 m along +x (10 m to the right: left = -0.1), follower 4
        // is 200 m away (beyond R_sense). The leader (0) is never a slot.
        let x = [1.0, 0.0, 0.0, 10.0, 200.0];
        let y = [1.0, 0.0, 20.0, 0.0, 0.0];
        let psi = [0.0, PI / 2.0, PI / 2.0 + 0.5, -PI / 2.0, 0.0];
        let phi = [0.0, 0.0, 0.2, -0.1, 0.0];
        let u = Uavs { x: &x, y: &y, psi: &psi, phi: &phi };
        let mut out = [9.0; 15];
        neighbour_slots(u, 1, &params(3), &mut out);
        let near = &out[0..5];
        assert_eq!(near[0], 1.0);
        assert!(near[1].abs() < 1e-12 && (near[2] + 0.1).abs() < 1e-12, "{near:?}");
        // wrap(-pi/2 - pi/2) = -pi -> -1.
        assert!((near[3] + 1.0).abs() < 1e-12 && (near[4] + 0.1 / PI).abs() < 1e-15, "{near:?}");
        let next = &out[5..10];
        assert!((next[1] - 0.2).abs() < 1e-12 && next[2].abs() < 1e-12, "{next:?}");
        assert!((next[3] - 0.5 / PI).abs() < 1e-12 && (next[4] - 0.2 / PI).abs() < 1e-15);
        assert_eq!(&out[10..15], &[0.0; 5], "beyond R_sense: an empty slot");
        // A tie in distance: the lower id first.
        let x = [0.0, 0.0, 5.0, -5.0];
        let y = [50.0, 0.0, 0.0, 0.0];
        let z = [0.0; 4];
        let mut out = [0.0; 5];
        neighbour_slots(Uavs { x: &x, y: &y, psi: &z, phi: &z }, 1, &params(1), &mut out);
        assert_eq!(out[1], 0.05);
    }

    #[test]
    fn the_separation_term_at_zero_half_and_full_d_safe() {
        let p = params(4);
        let at = |d: f64| separation_penalty(&[0.0, d], &[0.0, 0.0], 1, &p);
        assert_eq!(at(0.0), 100.0);
        assert_eq!(at(7.5), 25.0);
        assert_eq!(at(15.0), 0.0);
        assert_eq!(at(40.0), 0.0);
        // Every UAV within d_safe counts, the leader included.
        let two = separation_penalty(&[0.0, 7.5, 15.0], &[0.0, 0.0, 0.0], 1, &p);
        assert_eq!(two, 50.0);
    }

    #[test]
    fn one_pass_over_the_pairs_gives_the_bits_of_the_scan_per_follower() {
        let mut state = 987654321u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut nb = Neighbourhood::default();
        for (n, side, k) in
            [(2usize, 30.0, 1usize), (3, 30.0, 4), (9, 60.0, 4), (40, 120.0, 4), (65, 400.0, 8), (30, 20.0, 2)]
        {
            for round in 0..20 {
                let mut x: Vec<f64> = (0..n).map(|_| side * next()).collect();
                let mut y: Vec<f64> = (0..n).map(|_| side * next()).collect();
                if round % 4 == 0 && n > 3 {
                    // Exact ties in distance and a UAV exactly at R_sense.
                    (x[2], y[2]) = (x[1] + 3.0, y[1]);
                    (x[3], y[3]) = (x[1] - 3.0, y[1]);
                    (x[n - 1], y[n - 1]) = (x[1] + 150.0, y[1]);
                }
                let psi: Vec<f64> = (0..n).map(|_| 7.0 * next() - 3.5).collect();
                let phi: Vec<f64> = (0..n).map(|_| next() - 0.5).collect();
                let p = FlockParams { neighbours: k, ..params(k) };
                nb.find(&x, &y, &p);
                let u = Uavs { x: &x, y: &y, psi: &psi, phi: &phi };
                for me in 1..n {
                    let (mut want, mut got) = (vec![0.0; SLOT_WIDTH * k], vec![1.0; SLOT_WIDTH * k]);
                    neighbour_slots(u, me, &p, &mut want);
                    nb.slots(u, me, &mut got);
                    assert_eq!(
                        want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        "n = {n}, k = {k}, UAV {me}"
                    );
                    assert_eq!(
                        separation_penalty(&x, &y, me, &p).to_bits(),
                        nb.penalty(me).to_bits(),
                        "n = {n}, UAV {me}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_check_counts_collisions_losses_and_the_closest_pair_like_the_quadratic_count() {
        let p = params(4);
        // Leader, then followers: 1 and 2 collide (2 m), 3 is 10 m from 2, 4 far away.
        let x = [100.0, 0.0, 2.0, 12.0, -60.0];
        let y = [0.0, 0.0, 0.0, 0.0, 30.0];
        let mut c = SeparationCheck::new(5);
        c.check(&x, &y, &p);
        let s = c.stats();
        assert_eq!((s.collisions, s.los_follower_substeps, s.follower_substeps), (1, 3, 4));
        assert_eq!(s.min_separation, 2.0);
        // Random clouds against the O(N^2) count.
        let mut state = 12345u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for n in [1usize, 2, 9, 40] {
            let mut c = SeparationCheck::new(n);
            let (mut want_col, mut want_los, mut want_min) = (0u64, 0u64, f64::INFINITY);
            for _ in 0..30 {
                let x: Vec<f64> = (0..n).map(|_| 80.0 * next()).collect();
                let y: Vec<f64> = (0..n).map(|_| 80.0 * next()).collect();
                c.check(&x, &y, &p);
                for i in 0..n {
                    let near = nearest_distance(&x, &y, i);
                    want_los += (i > 0 && near < 15.0) as u64;
                    want_min = want_min.min(near);
                    for j in i + 1..n {
                        want_col += (((x[i] - x[j]).powi(2) + (y[i] - y[j]).powi(2)).sqrt() < 3.0) as u64;
                    }
                }
            }
            let s = c.stats();
            assert_eq!((s.collisions, s.los_follower_substeps), (want_col, want_los), "n = {n}");
            assert_eq!(s.min_separation, want_min, "n = {n}");
        }
    }
}
